"""Subcommand modules of `avops`; each registers its commands on mission.cliapp.app."""
