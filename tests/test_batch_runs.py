"""avops batch flying real runs on Dask: a 4-run batch, 1 vs 2 workers, an external scheduler and worker, a killed run, resume, Ctrl-C."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import psutil
import pytest

from logs import topics
from logs.reader import load_run, open_log
from mission import batch_results
from mission.scenario import load_scenario

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "examples" / "paper.toml"  # three vehicles, one target: about 20 s of wall time per run
SLOWER = ("--speedup", "10")  # half the scenario's pace: runs keep it on a busy 2-core machine


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "mission", "batch", *args]


def _batch(cwd: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(_cmd(str(SCENARIO), *SLOWER, *args), capture_output=True, text=True, timeout=timeout, cwd=cwd)


def _summary(out: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((out / "summary.json").read_text())


def _executed(path: Path) -> dict[tuple[str, str], tuple[str, float]]:
    """(target, task) -> (vehicle that did it, mission time done) from a run's /tasks events."""
    return {(e["target"], e["task"]): (e["vehicle"], e["time_s"]) for e in load_run(path).tasks if e["event"] == "done"}


def _wait_for(predicate, timeout_s: float, what: str):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = predicate()
        if found:
            return found
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _run_processes(parent: psutil.Process, marker: str = "") -> list[psutil.Process]:
    """The `avops batch-run` processes below `parent` (whose job directory contains `marker`) that have started vehicles."""
    out = []
    for p in parent.children(recursive=True):
        try:
            cmd = " ".join(p.cmdline())
            if "batch-run" in cmd and marker in cmd and p.children():
                out.append(p)
        except psutil.Error:
            continue
    return out


def _gone(pids: list[int], timeout_s: float) -> list[int]:
    deadline = time.monotonic() + timeout_s
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.2)
    return alive


@pytest.fixture(scope="module")
def four(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """`avops batch examples/paper.toml --runs 4 --workers 2` (default --vary wind,turbulence)."""
    cwd = tmp_path_factory.mktemp("four")
    return cwd / "out", _batch(cwd, "--runs", "4", "--workers", "2", "--out", str(cwd / "out"))


def test_four_run_batch_writes_every_mcap_and_the_summaries(four: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    """A 4-run batch on the default LocalCluster: exit 0, run-0..3.mcap complete with their seeds, summaries of 4 runs."""
    out, proc = four
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Dask dashboard: http://127.0.0.1:" in proc.stderr
    sc = load_scenario(SCENARIO)
    data = _summary(out)
    assert [r["seed"] for r in data["runs"]] == [0, 1, 2, 3]
    for r in data["runs"]:
        assert r["status"] == "completed" and r["resumed"] is False, r
        assert r["variation"] == batch_results.draw_variation(sc, r["seed"], batch_results.DEFAULT_VARY).to_json()
        path = out / f"run-{r['seed']}.mcap"
        info = open_log(path).info()
        run_meta = info.metadata[topics.RUN_METADATA]
        assert info.complete and run_meta["seed"] == str(r["seed"]) and run_meta["speedup"] == "10.0"
        assert r["tasks_planned"] == 3 and r["planned_makespan_s"] > 0 and r["wall_s"] > 0
    d = data["distribution"]
    assert (d["runs"], d["completed"], d["failed"]) == (4, 4, 0)
    execd = sorted(r["executed_makespan_s"] for r in data["runs"] if r["executed_makespan_s"] is not None)
    assert d["executed_makespan_s"]["n"] == len(execd) and d["executed_makespan_s"]["median"] == pytest.approx(
        (execd[(len(execd) - 1) // 2] + execd[len(execd) // 2]) / 2)
    lines = (out / "summary.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["0", "1", "2", "3", "median", "p5", "p95"]
    assert (out / "summary.png").read_bytes()[:4] == b"\x89PNG"


def test_external_scheduler_and_one_worker_give_the_same_runs(four: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path) -> None:
    """`dask scheduler` and one `dask worker` as separate processes on loopback, reached with --scheduler: seed 0 gives
    the same plan and assignments as on 2 local workers, and executed task times within 1 %."""
    out4, proc4 = four
    assert proc4.returncode == 0
    dask = str(Path(sys.executable).with_name("dask"))  # the `dask` command of this environment
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)]
    try:
        address = _wait_for(lambda: sched_file.exists() and json.loads(sched_file.read_text() or "{}").get("address"), 60, "the scheduler")
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        with distributed.Client(address, timeout="30s") as probe:  # the worker registers before the batch starts
            probe.wait_for_workers(1, timeout=90)
        out = tmp_path / "out"
        proc = _batch(tmp_path, "--runs", "1", "--scheduler", address, "--out", str(out))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _summary(out)["batch"]["workers"] == 1
    for seed in (0,):
        one, two = out / f"run-{seed}.mcap", out4 / f"run-{seed}.mcap"
        p1, p2 = load_run(one).plans[0]["plan"], load_run(two).plans[0]["plan"]
        assert p1["routes"] == p2["routes"] and p1["tasks"] == p2["tasks"], f"seed {seed}: the initial plans differ"
        e1, e2 = _executed(one), _executed(two)
        # a run whose dispatch ended after its mission epoch started its clocks before the missions were in
        late = [n for d in (out, out4) for n in json.loads((d / f"run-{seed}.json").read_text())["result"]["notes"] if "after the mission epoch" in n]
        assert e1.keys() == e2.keys() and len(e1) == 3, (seed, e1, e2, late)
        for key in e1:
            assert e1[key][0] == e2[key][0], f"seed {seed} {key}: done by {e1[key][0]} with 1 worker, {e2[key][0]} with 2"
            assert e1[key][1] == pytest.approx(e2[key][1], rel=0.01), f"seed {seed} {key}: {e1[key][1]} s vs {e2[key][1]} s; {late}"


def test_killed_run_is_failed_the_others_complete_and_resume_skips_completed(
        four: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path) -> None:
    """Re-running a batch skips complete MCAPs (0, 1), runs a missing (2) and a truncated one (3); run 3's process
    killed with SIGKILL is recorded failed, the batch goes on and exits 1; the worker running run 2 killed with
    SIGKILL is restarted by Dask, which runs 2 again to completion; no killed run's processes outlive it."""
    out4, proc4 = four
    assert proc4.returncode == 0
    out = tmp_path / "out"
    shutil.copytree(out4, out)
    (out / "run-2.mcap").unlink()
    data = (out / "run-3.mcap").read_bytes()
    (out / "run-3.mcap").write_bytes(data[: len(data) // 3])
    kept = {s: (out / f"run-{s}.mcap").stat().st_mtime_ns for s in (0, 1)}
    proc = subprocess.Popen(_cmd(str(SCENARIO), *SLOWER, "--runs", "4", "--workers", "2", "--out", str(out)), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        parent = psutil.Process(proc.pid)
        victim = _wait_for(lambda: _run_processes(parent, "avops-batch-3-"), 120, "run 3 to start its vehicles")[0]
        vehicles = [c.pid for c in victim.children()]
        victim.send_signal(signal.SIGKILL)
        # and the Dask worker process running run 2: Dask's nanny restarts it and the scheduler runs 2 again
        first_2 = _wait_for(lambda: _run_processes(parent, "avops-batch-2-"), 120, "run 2 to start its vehicles")[0]
        orphans = [first_2.pid] + [c.pid for c in first_2.children()]
        first_2.parent().send_signal(signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, stderr[-3000:]
    assert "4 runs, 2 already complete (skipped), 2 to run" in stderr
    assert _gone(vehicles, 10) == [] and _gone(orphans, 10) == []
    runs = {r["seed"]: r for r in _summary(out)["runs"]}
    assert [runs[s]["status"] for s in range(4)] == ["completed", "completed", "completed", "failed"]
    assert [runs[s]["resumed"] for s in range(4)] == [True, True, False, False]
    assert "seed 3: the run process killed by signal 9 (SIGKILL)" in runs[3]["error"]
    assert {s: (out / f"run-{s}.mcap").stat().st_mtime_ns for s in (0, 1)} == kept
    assert batch_results.is_complete(out / "run-2.mcap") and runs[2]["tasks_planned"] == 3
    assert "failed: seed 3: RunFailedError: seed 3: the run process killed by signal 9" in stdout


def test_interrupt_stops_every_process_it_started(tmp_path: Path) -> None:
    """SIGINT to `avops batch` while two runs fly: exit 130, and the cluster, the run processes and their vehicles all end."""
    proc = subprocess.Popen(_cmd(str(SCENARIO), *SLOWER, "--runs", "2", "--workers", "2", "--vary", "none", "--out", str(tmp_path / "out")),
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        parent = psutil.Process(proc.pid)
        _wait_for(lambda: len(_run_processes(parent)) == 2, 120, "two runs to start their vehicles")
        started = [p.pid for p in parent.children(recursive=True)]
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr[-3000:]
    assert _gone(started, 15) == []
