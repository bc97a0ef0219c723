"""Baseline policies registered by this plugin next to HEP (``dp3``), for comparisons on the same data and envs."""
