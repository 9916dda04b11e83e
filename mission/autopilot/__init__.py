"""The simulated autopilot behind `avops vehicle`: mission protocol, commands, telemetry, navigation, paced loop."""
