"""Mission: scenarios, MAVLink vehicles and dispatch, the executive, and every `avops` command."""
