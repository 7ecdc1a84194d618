"""The SelfVoxeLO network."""
