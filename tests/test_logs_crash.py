"""Crash safety: a recording child killed with SIGKILL leaves a file whose complete part info and report read."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from logs import topics
from logs.reader import open_log

ROOT = Path(__file__).resolve().parents[1]
NS_PER_S = 1_000_000_000

CHILD = textwrap.dedent(
    """
    import sys, time
    from logs.recorder import Recorder
    from logs.synthetic import make_run

    run = make_run(3, 1, seed=5, rate_hz=1.0, mavlink_rate_scale=0.05)
    rec = Recorder(sys.argv[1], run.start_unix_s, {"command_line": "crash test"})
    run.replay(rec)
    print("ready", len(run.calls), run.duration_s, flush=True)
    i = 0
    while True:
        rec.fix("tail", run.duration_s + i * 0.02, 47.0 + i * 1e-6, 8.0, 100.0)
        print(i, time.time_ns(), flush=True)  # after the call returned: published
        i += 1
        time.sleep(0.02)
    """
)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mission", *args], capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_sigkill_mid_run_loses_at_most_the_last_second(tmp_path: Path) -> None:
    """Every message published more than 1 s of wall time before SIGKILL is recovered; info and report work."""
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    published: list[tuple[int, int]] = []
    header: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert child.stdout is not None
        for line in child.stdout:
            parts = line.split()
            if parts[0] == "ready":
                header.extend(parts[1:])
                ready.set()
            else:
                published.append((int(parts[0]), int(parts[1])))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(60), "the child never finished its run"
        deadline = time.monotonic() + 30
        while (not published or published[-1][1] - published[0][1] < 2.5 * NS_PER_S) and time.monotonic() < deadline:
            time.sleep(0.05)
        kill_ns = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(10)
    reader.join(10)
    assert child.returncode == -signal.SIGKILL

    log = open_log(path)
    info = log.info()
    assert not info.complete and info.missing is not None
    recovered = {round((m.data["time_s"] - float(header[1])) / 0.02) for m in log.messages([topics.fix_topic("tail")])}
    old_enough = {i for i, wall_ns in published if wall_ns < kill_ns - NS_PER_S}
    assert len(old_enough) > 50
    assert old_enough <= recovered
    # the whole run before the tail was published long before the kill: all of it is there
    # (each replayed call makes one message; the plan also writes a /log line)
    before_tail = sum(c.message_count for c in info.channels if c.topic != topics.fix_topic("tail"))
    assert before_tail == int(header[0]) + 1

    shown = _cli("logs", "info", str(path))
    assert shown.returncode == 0, shown.stderr
    assert "INCOMPLETE" in shown.stdout and "missing: no summary or footer" in shown.stdout
    assert "/vehicles/tail/fix" in shown.stdout and "Traceback" not in shown.stderr
    report = _cli("logs", "report", str(path), "--json")
    assert report.returncode == 0, report.stderr
    body = json.loads(report.stdout)
    assert body["summary"]["tasks_planned"] == body["summary"]["tasks_executed"] == 3
    assert all(t["executed_s"] is not None for t in body["tasks"])
    assert "the log is incomplete" in report.stderr


INTERRUPTED_CHILD = textwrap.dedent(
    """
    import sys, time
    from logs.recorder import Recorder

    rec = Recorder(sys.argv[1], 1_797_000_000.0)
    print("ready", flush=True)
    i = 0
    try:
        while True:  # records from the main thread, where SIGINT lands
            rec.fix("uav1", i * 0.01, 47.0 + i * 1e-7, 8.0, 100.0)
            rec.mavlink("uav1", i * 0.01, "rx", bytes(30), "ATTITUDE", {"roll": 0.1 * i, "seq": i})
            i += 1
    except KeyboardInterrupt:
        rec.close()
        print("closed", 2 * i, flush=True)
    """
)


def test_ctrl_c_while_recording_on_the_main_thread_leaves_a_whole_file(tmp_path: Path) -> None:
    """SIGINT at any moment of a busy main-thread recording: closing gives a complete file whose every chunk reads."""
    for attempt in range(3):
        path = tmp_path / f"interrupted-{attempt}.mcap"
        # SIGINT back to its default in the child: a suite started as a background job inherits it ignored
        child = subprocess.Popen([sys.executable, "-c", INTERRUPTED_CHILD, str(path)], stdout=subprocess.PIPE, text=True, cwd=ROOT,
                                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "ready"
            time.sleep(0.4 + 0.37 * attempt)
            child.send_signal(signal.SIGINT)
            out, _ = child.communicate(timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait(10)
        assert child.returncode == 0
        recorded = int(out.split()[-1])
        log = open_log(path)
        assert log.complete
        messages = list(log.messages())
        # every call that returned is in the file (the interrupted one, if any, may be too)
        assert recorded <= len(messages) <= recorded + 2
        assert log.info().message_count == len(messages)
