"""Model against flight: each planned leg of generated scenarios flown by `avops vehicle` at cruise, without the
executive's pacing or holds, timed from its start to its task's acceptance, against the model's time.

    python benchmarks/fidelity_legs.py --scenarios 20 [--seed S] [--speedup X]

Each seed's scenario (`mission.scenario_gen.generate_scenario`) is flown by `avops run` with pacing off
(`RunOptions(pace=False)`): the missions are what the one flight geometry built, flown as they are. A leg
runs from the vehicle's previous task (or the mission's start) to the next one; its flown time is the
difference of the recorded `done` times, its model time the `model_leg_s` each done task records. Legs
after a replan are left out (the replanned missions start where the fleet flew straight on to). Prints
the median, 95th percentile and maximum relative error, overall and per class (aircraft, turnarounds,
descents over 300 m, calm / wind), and the 5 worst legs with their seeds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import tomllib
from pathlib import Path

# benchmarks/dynamics.py and benchmarks/logs.py are named like packages: keep this directory off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from logs.reader import load_run  # noqa: E402
from mission.run import RunOptions, run_scenario  # noqa: E402
from mission.scenario_gen import generate_scenario  # noqa: E402


def legs_of(seed: int, speedup: float, workdir: Path) -> list[dict]:
    """The legs of one seed's run: vehicle, aircraft, classes, flown and model seconds."""
    text = generate_scenario(seed)
    doc = tomllib.loads(text)
    aircraft = {v["name"]: v["aircraft"] for v in doc["vehicles"]}
    windy = doc["environment"]["wind_speed_m_s"] > 0.0 or doc["environment"]["turbulence"] != "none"
    path = workdir / f"gen-{seed}.toml"
    path.write_text(text)
    out = workdir / f"gen-{seed}.mcap"
    run_scenario(path, RunOptions(out_path=out, speedup=speedup, progress=False, pace=False))
    run = load_run(out)
    replans = [p["time_s"] for p in run.plans if p["revision"] > 0]
    first_replan_s = min(replans) if replans else float("inf")
    done = sorted((e for e in run.tasks if e.get("event") == "done" and e.get("model_leg_s") is not None),
                  key=lambda e: e["time_s"])
    legs, last = [], {}
    for e in done:
        v = e["vehicle"]
        start = last.get(v, 0.0)
        last[v] = e["executed_s"]
        if e["executed_s"] >= first_replan_s:
            continue
        flown = e["executed_s"] - start
        legs.append({"seed": seed, "vehicle": v, "aircraft": aircraft[v], "target": e["target"], "task": e["task"],
                     "flown_s": flown, "model_s": e["model_leg_s"], "rel": (flown - e["model_leg_s"]) / e["model_leg_s"],
                     "turnaround": start > 0.0 and e["task"] == "attack" and v in _classified(done, e),
                     "descent": e.get("leg_start_alt_m", 0.0) - e.get("planned_alt_m", 0.0) > 300.0, "windy": windy})
    return legs


def _classified(done: list[dict], attack: dict) -> set[str]:
    """Vehicles that classified the attack's target right before (a turnaround)."""
    prior = [e for e in done if e["vehicle"] == attack["vehicle"] and e["executed_s"] < attack["executed_s"]]
    return {attack["vehicle"]} if prior and prior[-1]["target"] == attack["target"] and prior[-1]["task"] == "classify" else set()


def _row(name: str, legs: list[dict]) -> str:
    if not legs:
        return f"{name:24} {'-':>5}"
    errs = sorted(abs(x["rel"]) for x in legs)
    p95 = errs[min(len(errs) - 1, int(0.95 * len(errs)))]
    return f"{name:24} {len(legs):5d} {100 * statistics.median(errs):8.2f} % {100 * p95:8.2f} % {100 * errs[-1]:8.2f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=20.0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    legs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="avops-legs-") as tmp:
        for seed in range(args.seed, args.seed + args.scenarios):
            try:
                got = legs_of(seed, args.speedup, Path(tmp))
            except Exception as exc:  # a seed that cannot run is reported, the others still count
                print(f"seed {seed}: {type(exc).__name__}: {exc}", file=sys.stderr)
                continue
            legs += got
            print(f"seed {seed}: {len(got)} legs", file=sys.stderr, flush=True)
    print(f"model against flight: {len(legs)} legs of {args.scenarios} generated scenarios (seeds {args.seed}.."
          f"{args.seed + args.scenarios - 1}), flown by avops vehicle at {args.speedup:g}x without pacing, "
          f"{time.perf_counter() - t0:.0f} s wall, load {os.getloadavg()[0]:.1f}")
    print(f"{'class':24} {'legs':>5} {'median':>10} {'p95':>10} {'max':>10}   |flown - model| / model")
    print(_row("all", legs))
    for ac in sorted({x["aircraft"] for x in legs}):
        print(_row(f"aircraft {ac}", [x for x in legs if x["aircraft"] == ac]))
    print(_row("turnarounds", [x for x in legs if x["turnaround"]]))
    print(_row("descents over 300 m", [x for x in legs if x["descent"]]))
    print(_row("calm", [x for x in legs if not x["windy"]]))
    print(_row("wind or turbulence", [x for x in legs if x["windy"]]))
    print("worst legs:")
    for x in sorted(legs, key=lambda x: -abs(x["rel"]))[:5]:
        print(f"  seed {x['seed']} {x['vehicle']} ({x['aircraft']}) {x['task']} {x['target']}: flown {x['flown_s']:.1f} s, "
              f"model {x['model_s']:.1f} s ({100 * x['rel']:+.2f} %)")


if __name__ == "__main__":
    main()
