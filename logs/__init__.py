"""MCAP logs of plan and execution: recorder, reader, report and plots."""
