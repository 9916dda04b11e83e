"""Pins the project's import rules: one-way package imports and one wrapper module per domain library."""

from __future__ import annotations

import ast
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mission", "dynamics", "planner", "logs")

# domain library -> the only modules of ours allowed to import it
WRAPPERS = {
    "casadi": {"planner/milp.py"},
    "jsbsim": {"dynamics/fdm.py"},
    "pymavlink": {"mission/link.py"},
    "mcap": {"logs/mcap_writer.py", "logs/reader.py"},
}
FORBIDDEN = {
    "planner": {"mission", "dynamics", "logs"},
    "dynamics": {"mission", "planner", "logs"},
    "logs": {"mission", "planner", "dynamics"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _sources() -> list[Path]:
    return [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]


def test_packages_import_one_way() -> None:
    """planner, dynamics and logs never import mission; planner imports neither dynamics nor logs."""
    bad = []
    for path in _sources():
        pkg = path.relative_to(ROOT).parts[0]
        for name in _imports(path) & FORBIDDEN.get(pkg, set()):
            bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert bad == []


def test_domain_libraries_have_one_wrapper_each() -> None:
    """casadi, jsbsim, pymavlink and mcap are each imported only in their wrapper module(s)."""
    bad = []
    for path in _sources():
        rel = path.relative_to(ROOT).as_posix()
        for lib, allowed in WRAPPERS.items():
            if lib in _imports(path) and rel not in allowed:
                bad.append(f"{rel} imports {lib}")
    assert bad == []


def test_every_module_says_what_it_is_for() -> None:
    """Every module of ours opens with a one-line docstring."""
    missing = [str(p.relative_to(ROOT)) for p in _sources() if ast.get_docstring(ast.parse(p.read_text())) is None]
    assert missing == []


def test_ci_runs_the_readme_test_command() -> None:
    """.ci/run runs the README's test command exactly (the second quick-start command)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"^#+[^\n]*quick[ -]?start[^\n]*\n(.*?)```[a-z]*\n(.*?)```", readme, re.I | re.S | re.M)
    assert block is not None
    commands = [line.strip() for line in block.group(2).splitlines() if line.strip() and not line.startswith("#")]
    assert len(commands) == 2
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert commands[1] in ci_lines


def test_vendored_table_schema_matches_shared() -> None:
    """planner's copy of table.schema.json is the shared one, byte for byte (when ../shared is beside us)."""
    shared = ROOT.parent / "shared" / "table.schema.json"
    ours = ROOT / "planner" / "table.schema.json"
    if not shared.exists():
        # a user's clone has no ../shared: the vendored copy is then the project's own (CI has it and checks)
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("../shared/table.schema.json missing beside the clone (CI=true requires it)")
        pytest.skip("../shared/table.schema.json is not beside this clone: nothing to compare the vendored copy with")
    assert ours.read_bytes() == shared.read_bytes()


# the one flight geometry (dynamics/task_geometry.py): who may read the task-height keys, place a point at a
# bearing and distance, or hold a tolerance or acceptance radius of their own
HEIGHT_KEYS = {"classify_agl_m", "attack_agl_m", "verify_agl_m", "altitude_step_m"}
GEOMETRY = "dynamics/task_geometry.py"
# the scenario's TOML model declares the keys (the file edge); the generator draws scenario positions
HEIGHT_KEY_EDGES = {GEOMETRY, "mission/scenario.py"}
POINT_PLACERS = {GEOMETRY, "dynamics/geodesy.py", "dynamics/flight_time.py", "dynamics/aircraft.py", "mission/scenario_gen.py"}


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_the_flight_geometry_lives_in_one_module() -> None:
    """No module but task_geometry reads the task-height keys (the scenario model only declares them), places a
    point at a bearing and distance (geodesy's direct), or defines a tolerance or acceptance radius of its own."""
    offenders = []
    for path in _sources():
        rel = _rel(path)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if rel not in HEIGHT_KEY_EDGES:
                if isinstance(node, ast.Attribute) and node.attr in HEIGHT_KEYS:
                    offenders.append(f"{rel}:{node.lineno} reads .{node.attr}")
                if isinstance(node, ast.Constant) and node.value in HEIGHT_KEYS:
                    offenders.append(f"{rel}:{node.lineno} names {node.value!r}")
            if rel not in POINT_PLACERS and isinstance(node, ast.ImportFrom) and node.module == "dynamics.geodesy":
                placed = {a.name for a in node.names} & {"direct", "direct_deg"}
                if placed:
                    offenders.append(f"{rel}:{node.lineno} imports {sorted(placed)} (places points)")
            if rel != GEOMETRY and isinstance(node, ast.Assign):
                for target in node.targets:
                    if isinstance(target, ast.Name) and re.search(r"ALT_TOLERANCE|ACCEPTANCE_RADIUS|TURN_RADIUS", target.id):
                        offenders.append(f"{rel}:{node.lineno} defines {target.id}")
    assert offenders == [], "\n".join(offenders)
