"""testbed.run."""
