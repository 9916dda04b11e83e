"""The planner: the MILP of classify → attack → verify task assignment and scheduling over a fleet."""
