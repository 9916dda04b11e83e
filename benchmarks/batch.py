"""Benchmark: `avops batch` throughput in runs/hour on a LocalCluster of 1 and of 2 workers, and the ratio (goal >= 1.8x).

    python benchmarks/batch.py [--scenario examples/paper.toml] [--runs 8] [--workers 1,2] [--speedup X] [--vary wind,turbulence]

Each worker count flies the same seeds (0 .. runs-1) into a fresh directory; throughput is completed runs per hour
of batch wall time, with the cluster start and without it (from the cluster being up to the last result). Also printed: the median wall time of one run and how many failed.
The machine is shared: figures are contention-bound when other work runs, and never fail anything.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.batch import BatchSpec, run_batch  # noqa: E402
from mission.batch_results import RunStatus, parse_vary  # noqa: E402


def measure(scenario: Path, runs: int, workers: int, speedup: float | None, vary: str) -> dict:
    """One batch of `runs` runs on `workers` local workers: wall seconds, runs/hour, per-run wall seconds."""
    with tempfile.TemporaryDirectory(prefix=f"avops-bench-batch-{workers}-") as out:
        spec = BatchSpec(scenario, runs, out, seed=0, vary=parse_vary(vary), speedup=speedup)
        start = time.perf_counter()
        up: list[float] = []
        summary = run_batch(spec, workers=workers, on_start=lambda _: up.append(time.perf_counter()))
        wall_s = time.perf_counter() - start
        flying_s = time.perf_counter() - (up[0] if up else start)  # from the cluster being up to the last result
    done = [r for r in summary.records if r.status is RunStatus.COMPLETED]
    run_walls = [r.wall_s for r in done if r.wall_s is not None]
    return {"workers": workers, "wall_s": wall_s, "completed": len(done), "failed": len(summary.records) - len(done),
            "runs_per_hour": 3600.0 * len(done) / wall_s, "steady_per_hour": 3600.0 * len(done) / flying_s,
            "run_wall_s": statistics.median(run_walls) if run_walls else float("nan")}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "examples" / "paper.toml"))
    ap.add_argument("--runs", type=int, default=8, help="runs per worker count (few runs leave a worker idle at the end)")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--speedup", type=float, default=None, help="every run's speedup (default: the scenario's)")
    ap.add_argument("--vary", default="wind,turbulence")
    args = ap.parse_args(argv)
    counts = [int(w) for w in args.workers.split(",")]
    print(f"scenario {args.scenario}, {args.runs} runs per worker count, --vary {args.vary}, speedup {args.speedup or 'scenario'}")
    print(f"{'workers':>7} {'batch wall s':>12} {'runs/hour':>10} {'w/o cluster start':>17} {'run wall s (median)':>20} {'completed':>9} {'failed':>6}")
    results = []
    for w in counts:
        r = measure(Path(args.scenario), args.runs, w, args.speedup, args.vary)
        results.append(r)
        print(f"{w:>7} {r['wall_s']:>12.1f} {r['runs_per_hour']:>10.1f} {r['steady_per_hour']:>17.1f} {r['run_wall_s']:>20.1f} "
              f"{r['completed']:>9} {r['failed']:>6}", flush=True)
    base, steady = results[0]["runs_per_hour"], results[0]["steady_per_hour"]
    for r in results[1:]:
        ratio = r["runs_per_hour"] / base if base else float("nan")
        ratio_steady = r["steady_per_hour"] / steady if steady else float("nan")
        print(f"throughput {r['workers']} workers / {results[0]['workers']}: {ratio:.2f}x with the cluster start, "
              f"{ratio_steady:.2f}x without (goal >= 1.8x with 2 workers)")


if __name__ == "__main__":
    main()
