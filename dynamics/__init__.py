"""Flight dynamics: JSBSim aircraft, guidance, geodesy and flight-time tables."""
