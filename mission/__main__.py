"""`python -m mission` runs the avops command line (what the `avops` script runs)."""

from mission.cli import main

main()
