"""The labeling app's panels: edge view (panoramas, buttons), map view, queue controls."""
