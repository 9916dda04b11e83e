"""Under `--loss 0.3` (each packet in and out dropped with p = 0.3, seeded) every upload still succeeds and verifies."""

from __future__ import annotations

import json

import pytest

import mavlink_client as mc
from dynamics.geodesy import direct_deg
from mission.dispatch import Dispatcher, DispatchTimeouts


def twenty_items() -> list:
    """Home and 19 waypoints of distinct positions and altitudes."""
    items = [mc.home_item(47.0, 8.0, 1000.0)]
    lat, lon = 47.0, 8.0
    for seq in range(1, 20):
        lat, lon, _ = direct_deg(lat, lon, 90.0 * (seq % 4), 1000.0)
        items.append(mc.waypoint(seq, lat, lon, 1000.0 + seq, radius_m=30.0 + seq))
    return items


@pytest.mark.slow
def test_fifty_seeded_uploads_at_30_percent_loss_all_succeed_and_verify() -> None:
    """50 of 50 uploads of a 20-item mission through avops' dispatcher succeed and read back equal at loss 0.3."""
    vehicle = mc.start_vehicle("--loss", "0.3", "--seed", "7", "--mission-retry-s", "0.01", "--state-json",
                               alt=1000.0)
    try:
        # localhost answers in about a millisecond: short resend timeouts keep the test fast; 400 of them
        # (6 s of silence) before giving up, for a busy machine
        dispatcher = Dispatcher(timeouts=DispatchTimeouts(item_s=0.015, retries=400, command_s=0.2))
        dispatcher.connect("uav1", f"tcp:127.0.0.1:{vehicle.port}")
        items = twenty_items()
        verified = 0
        for _ in range(50):
            dispatcher.upload_and_verify("uav1", items)  # raises UploadError / VerifyError on failure
            verified += 1
        assert verified == 50
        assert mc.same_items(items[1:], dispatcher.download("uav1")[1:])  # strictly equal, not only as stored
        dispatcher.close()
    finally:
        vehicle.stop()
    state = json.loads(vehicle.final_stdout.strip().splitlines()[-1])
    sent = state["link"]["sent"]
    heard = state["link"]["received"] + state["link"]["dropped_rx"]
    assert 0.27 < state["link"]["dropped_tx"] / sent < 0.33
    assert 0.27 < state["link"]["dropped_rx"] / heard < 0.33
