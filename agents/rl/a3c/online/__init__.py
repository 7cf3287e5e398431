"""agents.rl.a3c.online."""
