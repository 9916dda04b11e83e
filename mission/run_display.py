"""avops run's live display on stderr (rich): mission time, tasks done, replans, and each vehicle's mode, item, height, airspeed and state."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterator

from mission.dispatch import Dispatcher
from mission.executive import Executive


@contextlib.contextmanager
def progress(enabled: bool, name: str, executive: Executive, dispatcher: Dispatcher,
             mission_time_s: Callable[[], float]) -> Iterator[Callable[[], None]]:
    """A rich live display on stderr (simulated time, tasks, vehicles) when `enabled` and it is a terminal; yields
    the update to call each step of the loop (it redraws at most 4 times a second)."""
    if not enabled or not sys.stderr.isatty():
        yield lambda: None
        return
    # rich only for a terminal: a run in a pipe, a batch worker or a test never loads it
    from rich.console import Console  # noqa: PLC0415
    from rich.live import Live  # noqa: PLC0415
    from rich.table import Table  # noqa: PLC0415

    ex = executive
    last = [0.0]

    def render() -> Table:
        done = sum(1 for s in ex.status.values() if s.done_time_s is not None)
        table = Table(title=f"{name}: mission time {mission_time_s():7.1f} s, tasks {done}/{len(ex.status)}, replans {ex.replans}")
        for col in ("vehicle", "mode", "item", "alt m", "airspeed m/s", "state"):
            table.add_column(col)
        for vehicle, tr in ex.tracks.items():
            st = dispatcher.state(vehicle)
            what = "lost" if tr.lost else "expended" if tr.expended else "sink" if tr.in_sink else "holding" if tr.holding else "flying"
            table.add_row(vehicle, st.mode_name, str(st.current_seq), f"{st.alt_m:.0f}", f"{st.airspeed_m_s:.1f}", what)
        return table

    with Live(render(), console=Console(stderr=True), refresh_per_second=4, transient=False) as live:
        def update() -> None:
            if time.monotonic() - last[0] > 0.25:
                last[0] = time.monotonic()
                live.update(render())
        yield update
