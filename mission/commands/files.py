"""`avops files`: command-line front end (registers on mission.cliapp.app)."""
