"""Simulated tasks (the paper's experiments), each a config plus a class registered by name."""
