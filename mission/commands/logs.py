"""`avops logs`: command-line front end (registers on mission.cliapp.app)."""
