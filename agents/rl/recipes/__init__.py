"""Training recipes: the runs that made the shipped policies, callable from ``testbed train``."""
