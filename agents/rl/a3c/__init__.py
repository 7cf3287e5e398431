"""agents.rl.a3c."""
