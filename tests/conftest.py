"""Suite-wide hooks: tests marked `sitl` need the ArduPlane SITL folder, skipped without it (failed under CI=true)."""

from __future__ import annotations

import os

import pytest

from mission.sitl import sitl_available, sitl_dir

SITL_HOWTO = (
    "an ArduPlane SITL binary `arduplane` (ArduPilot 4.5.6: ./waf configure --board sitl && ./waf plane) and "
    "`plane.parm` (ArduPilot's Tools/autotest/default_params/plane.parm) in $AVOPS_SITL_DIR or ../shared/sitl"
)


def pytest_runtest_setup(item: pytest.Item) -> None:
    # CI has ../shared beside the clone, so a missing SITL folder there is a broken CI, not a user's clone
    if item.get_closest_marker("sitl") is None or sitl_available():
        return
    reason = f"ArduPlane SITL not found in {sitl_dir()}: needs {SITL_HOWTO}"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{reason} (CI=true requires it)", pytrace=False)
    pytest.skip(reason)
