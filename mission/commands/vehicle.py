"""`avops vehicle`: command-line front end (registers on mission.cliapp.app)."""
