"""The MAVLink ground side, one module per capability (after MAVSDK's System): `mission.dispatch.Dispatcher` is its facade."""
