"""Subcommand modules of `avops`; each registers its commands on mission.cliapp.app."""

# The one place where avops imports its own modules inside functions on purpose: mission.cli imports only the
# subcommand's module, and each command imports what it alone needs when it runs, so `avops vehicle` (started once
# per simulated vehicle) and every other command start without the others' libraries (tests/test_architecture.py
# LOCAL_IMPORTS names each such import).
