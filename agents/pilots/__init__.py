"""agents.pilots."""
