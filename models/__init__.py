"""Torch models: backbones, the traversability network and the behaviour-cloning policy."""
