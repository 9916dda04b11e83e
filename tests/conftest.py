"""Suite-wide hooks: tests marked `sitl` need the ArduPlane SITL folder, skipped without it (failed under CI=true); one
demo run per session for the tests that read a real run's MCAP."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from mission.sitl import SITL_HOWTO, sitl_available, sitl_dir


def pytest_runtest_setup(item: pytest.Item) -> None:
    # CI has ../shared beside the clone, so a missing SITL folder there is a broken CI, not a user's clone
    if item.get_closest_marker("sitl") is None or sitl_available():
        return
    reason = f"ArduPlane SITL not found in {sitl_dir()} (an executable arduplane and plane.parm): {SITL_HOWTO}"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{reason} (CI=true requires it)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def demo_mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The MCAP of one `avops run examples/demo.toml` (seed 3, speedup 40), made once per session: the pictures' and the
    Foxglove layout's tests read it and leave it as it is."""
    from mission.run import RunOptions, run_scenario

    out = tmp_path_factory.mktemp("demo") / "demo.mcap"
    demo = Path(__file__).resolve().parents[1] / "examples" / "demo.toml"
    result = run_scenario(demo, RunOptions(out_path=out, seed=3, speedup=40.0, progress=False))
    assert result.exit_code in (0, 1)  # 1: a task not done, which the tests then see in the log
    return out
