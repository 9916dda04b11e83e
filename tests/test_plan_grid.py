"""benchmarks/plan_grid.py, the planner timed over a grid of generated sizes: its grid, tables, cells and printout."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from logs.errors import LimitError
from planner import Problem, Settings, solve

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "plan_grid.py"
_spec = importlib.util.spec_from_file_location("plan_grid", SCRIPT)
assert _spec is not None and _spec.loader is not None
grid = importlib.util.module_from_spec(_spec)
sys.modules["plan_grid"] = grid  # its dataclasses look their module up
_spec.loader.exec_module(grid)


def test_parse_grid_ranges_and_errors() -> None:
    """targets=N..M,vehicles=N..M (or a single N) give the inclusive ranges; anything else is a GridError naming the
    part; a size beyond the limits is refused before any cell."""
    g = grid.parse_grid("targets=3..6,vehicles=4..10")
    assert g.targets == (3, 4, 5, 6) and g.vehicles == tuple(range(4, 11))
    assert len(g.cells()) == 28 and g.cells()[0] == (3, 4) and g.cells()[-1] == (6, 10)
    assert grid.parse_grid("vehicles=2, targets=1").cells() == [(1, 2)]
    with pytest.raises(grid.GridError, match=r"--grid: targets: expected 1 <= N <= M, found '6..3'"):
        grid.parse_grid("targets=6..3,vehicles=4")
    with pytest.raises(grid.GridError, match=r"--grid: vehicles: expected N or N\.\.M \(integers\), found 'a..b'"):
        grid.parse_grid("targets=3,vehicles=a..b")
    with pytest.raises(grid.GridError, match=r"found no vehicles in 'targets=3'"):
        grid.parse_grid("targets=3")
    with pytest.raises(grid.GridError, match=r"expected targets=N..M,vehicles=N..M, found 'uavs=3'"):
        grid.parse_grid("targets=3,uavs=3")
    with pytest.raises(LimitError, match=r"--grid: targets: 200 targets exceed the limit of 40"):
        grid.parse_grid("targets=200,vehicles=4")


def test_generated_tables_are_valid_and_seeded() -> None:
    """Generated grid instances are valid per-vehicle fuzzy tables, the same for the same arguments; a cell plans
    them with planner.solve (the same objective as planning here), two attacks on two targets expend both vehicles."""
    t = grid.generated_table(4, 2, 3)
    assert t == grid.generated_table(4, 2, 3) and t != grid.generated_table(5, 2, 3)
    problem = Problem.from_table(t, source="generated")
    assert problem.n_targets == 2 and problem.n_vehicles == 3 and problem.is_fuzzy
    cell = grid.time_cell(1, 2, [0, 1], {"time_limit_s": 30.0})
    assert cell["statuses"] == ["optimal", "optimal"] and len(cell["seconds"]) == 2
    assert cell["max_s"] >= cell["median_s"] > 0
    direct = solve(Problem.from_table(grid.generated_table(1, 1, 2)), Settings(time_limit_s=30.0))
    assert cell["objectives"][1] == pytest.approx(direct.objective)
    assert grid.time_cell(2, 2, [0], {})["statuses"] == ["infeasible"]  # no vehicle left to verify


def test_a_cell_keeps_to_its_time_limit() -> None:
    """An instance's time limit covers checking its table and solving: with a limit shorter than the checks no
    solver runs (status none, no plan), however quick its heuristic; with room, the same instances are solved."""
    tight = grid.time_cell(3, 4, [0, 1], {"time_limit_s": 1e-6})
    assert tight["statuses"] == ["none", "none"] and tight["objectives"] == [None, None]
    roomy = grid.time_cell(3, 4, [0, 1], {"time_limit_s": 60.0})
    assert roomy["statuses"] == ["optimal", "optimal"] and all(o > 0 for o in roomy["objectives"])


def test_the_script_prints_one_row_per_cell(tmp_path: Path) -> None:
    """The script plans each cell in turn: its JSON has every cell in grid order with the statuses planned here;
    its text one row per cell; a bad --grid is a usage error (exit 2) naming it."""
    cmd = [sys.executable, str(SCRIPT), "--grid", "targets=1..2,vehicles=2", "--instances", "2", "--time-limit", "30"]
    out = json.loads(subprocess.run(cmd + ["--json"], capture_output=True, text=True, check=True, timeout=300, cwd=tmp_path).stdout)
    assert [(c["targets"], c["vehicles"], c["statuses"]) for c in out["cells"]] == [
        (1, 2, ["optimal", "optimal"]), (2, 2, ["infeasible", "infeasible"])]
    assert out["seeds"] == [0, 1] and out["settings"] == {"objective": "makespan", "solver": "cbc", "time_limit_s": 30.0}
    text = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=300, cwd=tmp_path).stdout.splitlines()
    rows = [line.split() for line in text if line.strip()[:1].isdigit()]
    assert [(r[0], r[1], r[4:]) for r in rows] == [("1", "2", ["optimal", "2"]), ("2", "2", ["infeasible", "2"])]
    bad = subprocess.run([sys.executable, str(SCRIPT), "--grid", "targets=3"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--grid: expected targets=N..M,vehicles=N..M, found no vehicles" in bad.stderr
