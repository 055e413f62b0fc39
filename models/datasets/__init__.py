"""Datasets exported from the store."""
