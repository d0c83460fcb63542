"""Datasets of push tuples: the object library, the on-disk tuple format and loaders."""
