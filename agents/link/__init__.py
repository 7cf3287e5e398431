"""agents.link."""
