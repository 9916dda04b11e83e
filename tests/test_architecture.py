"""Pins the project's import rules: one-way package imports and one wrapper module per domain library."""

from __future__ import annotations

import ast
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mission", "dynamics", "planner", "logs")

# domain library -> the only modules of ours allowed to import it
WRAPPERS = {
    "casadi": {"planner/milp.py"},
    "jsbsim": {"dynamics/fdm.py"},
    "pymavlink": {"mission/link/mavlink.py"},
    "mcap": {"logs/mcap_writer.py", "logs/reader.py"},
}
FORBIDDEN = {
    "planner": {"mission", "dynamics", "logs"},
    "dynamics": {"mission", "planner", "logs"},
    "logs": {"mission", "planner", "dynamics"},
}
# the only crossings of FORBIDDEN (issue 15 point 2): the planner's vocabulary is every package's, logs records
# plans and places fixes with the one geodesy. The flight-time table is the planner's input type (`Problem`: the
# planner reads table files into it), so dynamics, which builds it (with the tasks already done), and logs, which
# records it, name that one type, not its module
ALLOWED_CROSSINGS = {
    "dynamics": {"planner.vocabulary", "planner.problem.Problem", "planner.plan.DoneTask"},
    "logs": {"planner.vocabulary", "planner.plan", "planner.problem.Problem", "dynamics.geodesy"},
}
# the modules every package may import: what they may import of the planner themselves
VOCABULARY_IMPORTS = {
    "planner/vocabulary.py": set(),
    "planner/plan.py": {"planner.vocabulary", "planner.errors"},
    "planner/problem.py": {"planner.vocabulary", "planner.plan", "planner.errors"},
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


def _imported_modules(path: Path) -> list[tuple[int, str, str]]:
    """(line, module, module.name) of every absolute import in `path` (`import a.b`: ('a.b', 'a.b'))."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, alias.name, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.extend((node.lineno, node.module, f"{node.module}.{alias.name}") for alias in node.names)
    return out


def _crossings(path: Path, forbidden: set[str], allowed: set[str]) -> list[str]:
    bad = []
    where = _rel(path) if path.is_relative_to(ROOT) else path.name
    for line, module, named in _imported_modules(path):
        if module.split(".")[0] in forbidden and module not in allowed and named not in allowed:
            bad.append(f"{where}:{line} imports {named}")
    return bad


def test_packages_import_one_way() -> None:
    """planner, dynamics and logs never import mission; planner imports neither dynamics nor logs; dynamics
    imports of the planner only its vocabulary, logs only the vocabulary and the plan types, and of dynamics only
    the geodesy."""
    bad = []
    for path in _sources():
        pkg = path.relative_to(ROOT).parts[0]
        bad += _crossings(path, FORBIDDEN.get(pkg, set()), ALLOWED_CROSSINGS.get(pkg, set()))
    assert bad == [], "\n".join(bad)


def test_the_import_rules_catch_each_wrong_crossing(tmp_path: Path) -> None:
    """The allowances are exactly the vocabulary, the plan types, the table type and the geodesy: a crossing beside
    them is found."""
    probe = tmp_path / "probe.py"
    probe.write_text("from planner import vocabulary\nfrom planner.vocabulary import Task\nfrom planner.plan import Plan\n"
                     "from planner import Plan\nimport planner.solve\nfrom dynamics.geodesy import GeoPoint\n"
                     "from dynamics import fdm\nfrom mission.paths import NAME_RE\n"
                     "from planner.problem import Problem, MAX_TIME\nfrom planner.plan import DoneTask\n", encoding="utf-8")
    logs_bad = [b.split(" imports ")[1] for b in _crossings(probe, FORBIDDEN["logs"], ALLOWED_CROSSINGS["logs"])]
    assert logs_bad == ["planner.Plan", "planner.solve", "dynamics.fdm", "mission.paths.NAME_RE", "planner.problem.MAX_TIME"]
    dynamics_bad = [b.split(" imports ")[1] for b in _crossings(probe, FORBIDDEN["dynamics"], ALLOWED_CROSSINGS["dynamics"])]
    assert dynamics_bad == ["planner.plan.Plan", "planner.Plan", "planner.solve", "mission.paths.NAME_RE",
                            "planner.problem.MAX_TIME"]


def test_the_vocabulary_and_plan_types_stand_alone() -> None:
    """planner/vocabulary.py imports nothing of avops; planner/plan.py (the plan types) only the vocabulary and the
    planner's errors: so dynamics and logs importing them load neither casadi nor the rest of the planner."""
    bad = []
    for rel, allowed in VOCABULARY_IMPORTS.items():
        for line, module, _ in _imported_modules(ROOT / rel):
            if module.split(".")[0] in PACKAGES and module not in allowed:
                bad.append(f"{rel}:{line} imports {module}")
    assert bad == []


def test_importing_planner_does_not_load_casadi() -> None:
    """`import planner` (the vocabulary, plans, tables, settings) leaves casadi unloaded; planner.solve loads it,
    and `planner.solve` stays the function however planner/solve.py is first imported."""
    code = ("import sys, planner; assert 'casadi' not in sys.modules, 'import planner loaded casadi'; "
            "from planner.solve import make_instance; import planner.solve as s; from planner import solve; "
            "assert 'casadi' in sys.modules and callable(solve) and s is solve is planner.solve; "
            "assert planner.make_instance is make_instance and planner.Model.__module__ == 'planner.solve'")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=120)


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
# the flight geometry's in-flight queries (dynamics/in_flight.py: where to hold), the random and calibration legs
# (dynamics/legs.py, calibration.py) and the simulated approach to a leg's start
# (simulation.py) place their points; mission/characterise.py places the pattern it flies on an autopilot to measure
# it: no task, no turnaround
POINT_PLACERS = {GEOMETRY, "dynamics/in_flight.py", "dynamics/geodesy.py", "dynamics/legs.py", "dynamics/simulation.py",
                 "dynamics/calibration.py", "dynamics/aircraft.py", "mission/scenario_gen.py", "mission/characterise.py"}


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


# where each word is defined (an enum repeated elsewhere is the other module's second definition)
DEFINERS = ("planner/vocabulary.py", "planner/plan.py", "dynamics/fdm.py", "dynamics/table.py", "logs/topics.py",
            "mission/link/mavlink.py")
GEODESY = "dynamics/geodesy.py"
# WGS-84's semi-major axis, first eccentricity squared, inverse flattening; the mean Earth radius (IUGG)
EARTH_CONSTANTS = (6378137.0, 6.69437999014e-3, 298.257223563, 6371000.0, 6371008.8)
LINK = "mission/link/mavlink.py"


def _enums(tree: ast.AST) -> list[tuple[ast.ClassDef, frozenset[str], frozenset]]:
    """(class, member names, member values) of every Enum subclass in `tree`."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and any("Enum" in ast.unparse(b) for b in node.bases):
            members = [s for s in node.body if isinstance(s, ast.Assign) and len(s.targets) == 1
                       and isinstance(s.targets[0], ast.Name) and s.targets[0].id.isupper()]
            values = frozenset(s.value.value for s in members if isinstance(s.value, ast.Constant))
            out.append((node, frozenset(s.targets[0].id for s in members), values))
    return out


def _string_collections(tree: ast.Module) -> list[tuple[str, int, frozenset[str]]]:
    """(name, line, strings) of every module- or class-level tuple, list or set of string constants."""
    out = []
    for scope in [tree] + [n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]:
        for node in scope.body:
            target = node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1 else (
                node.target if isinstance(node, ast.AnnAssign) else None)
            value = node.value if isinstance(node, (ast.Assign, ast.AnnAssign)) else None
            if isinstance(target, ast.Name) and isinstance(value, (ast.Tuple, ast.List, ast.Set)) and value.elts and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in value.elts):
                out.append((target.id, node.lineno, frozenset(e.value for e in value.elts)))
    return out


def _link_mav_cmds() -> set[str]:
    """MAV_CMD_<name> of every command mission/link/mavlink.py defines (its MavCmd) or re-exports from pymavlink."""
    tree = ast.parse((ROOT / LINK).read_text(encoding="utf-8"))
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and "pymavlink" in n.module
                for a in n.names if a.name.startswith("MAV_CMD_")}
    defined = {f"MAV_CMD_{name}" for cls, names, _ in _enums(tree) if cls.name == "MavCmd" for name in names}
    assert defined, "mission/link/mavlink.py defines MavCmd, the one definition of the MAVLink commands"
    return imported | defined


def _second_definitions() -> dict[tuple[str, str], str]:
    """(module, name) -> what it defines again: an enum with another enum's members (names or values), a string
    collection listing an enum's values or member names, a MAVLink command outside mission/link/mavlink.py, an Earth
    constant outside dynamics/geodesy.py."""
    trees = {_rel(p): ast.parse(p.read_text(encoding="utf-8")) for p in _sources()}
    enums = sorted(((rel, cls, names, values) for rel, tree in trees.items() for cls, names, values in _enums(tree)),
                   key=lambda e: (e[0] not in DEFINERS, e[0]))
    mav_cmds = _link_mav_cmds()
    found: dict[tuple[str, str], str] = {}
    for i, (rel, cls, names, values) in enumerate(enums):
        for rel2, cls2, names2, values2 in enums[:i]:
            if names == names2 or (len(values) > 1 and values == values2 and all(isinstance(v, str) for v in values)):
                found[(rel, cls.name)] = f"enum {cls.name} repeats {rel2}'s {cls2.name}"
        if rel != LINK and any(f"MAV_CMD_{n}" in mav_cmds for n in names):
            found[(rel, cls.name)] = f"enum {cls.name} repeats MAVLink commands (link.MAV_CMD_*)"
    for rel, tree in trees.items():
        for name, line, strings in _string_collections(tree):
            for rel2, cls2, names2, values2 in enums:
                if len(strings) > 1 and strings in (values2, frozenset(n.lower() for n in names2)):
                    found[(rel, name)] = f"{name} (line {line}) lists {rel2}'s {cls2.name}"
        for node in ast.walk(tree):
            if rel != LINK and isinstance(node, ast.Assign) and any(
                    isinstance(t, ast.Name) and t.id.startswith("MAV_CMD_") for t in node.targets):
                found[(rel, node.targets[0].id)] = "a MAVLink command outside mission/link/mavlink.py"
            if rel != GEODESY and isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and any(
                    isinstance(node.value.value, float) and math.isclose(node.value.value, c) for c in EARTH_CONSTANTS):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        found[(rel, t.id)] = f"an Earth constant outside {GEODESY}"
    return found


def test_the_vocabulary_and_geodesy_are_defined_once() -> None:
    """Each word (the tasks, objectives, solvers, fuzzy methods, planners, formulations, turbulence, methods, link
    directions, MAVLink commands) and the Earth's figure is defined in one module; the others import it."""
    found = _second_definitions()
    assert found == {}, "\n".join(f"{m}: {n}: {why}" for (m, n), why in found.items())


# function-local imports of avops' own modules that remain (issue 15 point 5), each with its reason:
# (module, function, what it imports) -> why. Every other one fails, and so does an entry no longer found.
_COMMAND = ("the CLI's per-command registration: mission.cli imports only the subcommand's module, and a command "
            "imports its own libraries when it runs, so `avops vehicle` (one per simulated vehicle) and every other "
            "command start light")
LOCAL_IMPORTS = {
    ("mission/cliapp.py", "check_number", "mission.errors"): "not this change's file: mission.errors imports nothing, "
                                                             "so it can go to the top",
    ("mission/commands/aircraft.py", "_characterise_autopilot", "mission.characterise"): _COMMAND,
    ("mission/commands/aircraft.py", "_characterise_autopilot", "mission.dispatch"): _COMMAND,
    ("mission/commands/batch.py", "batch_command", "mission.batch"): _COMMAND,
    ("mission/commands/batch.py", "batch_command", "mission.batch_results"): _COMMAND,
    ("mission/commands/batch.py", "batch_command", "mission.scenario"): _COMMAND,
    ("mission/commands/batch.py", "batch_run_command", "mission.batch"): _COMMAND,
    ("mission/commands/dispatch.py", "_one_vehicle_per_autopilot", "mission.scenario"): _COMMAND,
    ("mission/commands/dispatch.py", "dispatch_command", "mission.scenario"): _COMMAND,
    ("mission/commands/files.py", "export_command", "dynamics.aircraft"): _COMMAND,
    ("mission/commands/files.py", "export_command", "mission.qgc"): _COMMAND,
    ("mission/commands/files.py", "export_command", "mission.scenario"): _COMMAND,
    ("mission/commands/logs.py", "report_command", "logs.html"): _COMMAND,
    ("mission/commands/logs.py", "plot_command", "logs.plot"): _COMMAND,
    ("mission/commands/logs.py", "layout_command", "logs.files"): _COMMAND,
    ("mission/commands/logs.py", "layout_command", "logs.layout"): _COMMAND,
    ("mission/commands/logs.py", "layout_command", "logs.events"): _COMMAND,
    ("mission/commands/run.py", "run_command", "logs.reader"): _COMMAND,
    ("mission/commands/run.py", "run_command", "logs.report"): _COMMAND,
    ("mission/commands/times.py", "_calibrate", "dynamics.aircraft"): _COMMAND,
    ("mission/commands/vehicle.py", "vehicle_command", "mission.link"): _COMMAND,
    ("mission/commands/vehicle.py", "vehicle_command", "mission.vehicle"): _COMMAND,
    ("mission/run.py", "_start", "logs.live"): "foxglove-sdk (logs.live's WebSocket server, ~0.2 s to import) "
                                               "only for `avops run --live`",
    ("planner/solve.py", "solve", "planner.baselines"): "a cycle: planner.baselines plans with solve's own steps "
                                                        "(make_instance, routes_plan, ...); it goes when those steps "
                                                        "leave solve.py",
}


def _local_imports() -> set[tuple[str, str, str]]:
    """(module, function, imported module) of every import of avops' own modules inside a function."""
    found = set()
    for path in _sources():
        for fn in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    # `from pkg import mod` imports the module (or package) pkg.mod
                    where = ROOT / node.module.replace(".", "/")
                    names = [f"{node.module}.{a.name}" if (where / f"{a.name}.py").exists()
                             or (where / a.name / "__init__.py").exists() else node.module for a in node.names]
                else:
                    continue
                found.update((_rel(path), fn.name, name) for name in names if name.split(".")[0] in PACKAGES)
    return found


def test_own_modules_are_imported_at_the_top() -> None:
    """Package code imports avops' own modules at the top of the module; the function-local imports that remain
    are exactly LOCAL_IMPORTS, each with its reason (55 at f037cea, before issue 15's imports moved; 24 now)."""
    found = _local_imports()
    assert sorted(found - set(LOCAL_IMPORTS)) == [], "import these at the top (or allowlist them with the reason)"
    assert sorted(set(LOCAL_IMPORTS) - found) == [], "gone: remove from LOCAL_IMPORTS"


# issue 15 acceptance 3: no class over 300 lines, no module over 600, in mission/, dynamics/ and logs/, but these
MAX_CLASS_LINES = 300
MAX_MODULE_LINES = 600
SIZED_PACKAGES = ("mission", "dynamics", "logs")
OVERSIZED = {
    "dynamics/fdm.py:Fdm": ("the one jsbsim wrapper (gym-jsbsim's Simulation): every JSBSim property avops reads or "
                            "sets, loading, trim, stepping, the atmosphere and the guidance's fast paths in one class, "
                            "so nothing else touches FGFDMExec"),
}


def _oversized() -> dict[str, int]:
    """'module' or 'module:Class' -> its lines, for every module and class over the limits."""
    found = {}
    for pkg in SIZED_PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if len(text.splitlines()) > MAX_MODULE_LINES:
                found[_rel(path)] = len(text.splitlines())
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.ClassDef) and node.end_lineno is not None:
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_CLASS_LINES:
                        found[f"{_rel(path)}:{node.name}"] = lines
    return found


def test_no_god_classes_or_modules() -> None:
    """No class over 300 lines and no module over 600 in mission/, dynamics/ and logs/, except those OVERSIZED
    names with the reason; an entry back within the limits must leave the list."""
    found = _oversized()
    new = {name: lines for name, lines in found.items() if name not in OVERSIZED}
    assert new == {}, f"over {MAX_CLASS_LINES} lines a class / {MAX_MODULE_LINES} a module: split them"
    assert sorted(set(OVERSIZED) - set(found)) == [], "within the limits now: remove from OVERSIZED"


# issue 15 acceptance 5: the new wrong-way imports. The simulated autopilot (mission/vehicle.py, and the subpackage
# it becomes) knows MAVLink and dynamics, never plans, the ground side (mission.dispatch, the facade, and
# mission/ground/, its capabilities) or the executive; the executive sees the ground side's facade, never a socket.
AUTOPILOT_FORBIDDEN = ("planner", "mission.executive", "mission.dispatch", "mission.ground", "mission.run",
                       "mission.batch")
SOCKET_MODULES = ("socket", "select", "selectors", "socketserver", "asyncio", "mission.link")


def _wrong_way(path: Path, forbidden: tuple[str, ...]) -> list[str]:
    where = _rel(path) if path.is_relative_to(ROOT) else path.name
    return [f"{where}:{line} imports {named}" for line, module, named in _imported_modules(path)
            if any(m == f or m.startswith(f + ".") for f in forbidden for m in (module, named))]


def test_the_autopilot_and_the_executive_import_one_way() -> None:
    """The simulated autopilot imports neither the planner nor the ground side, the executive or the runner; the
    executive and its pacing import no socket library nor the link (they talk to vehicles through the dispatcher)."""
    autopilot = [ROOT / "mission" / "vehicle.py", *sorted((ROOT / "mission" / "autopilot").rglob("*.py"))]
    bad = [b for path in autopilot if path.exists() for b in _wrong_way(path, AUTOPILOT_FORBIDDEN)]
    bad += [b for name in ("executive.py", "pacing.py") for b in _wrong_way(ROOT / "mission" / name, SOCKET_MODULES)]
    assert bad == [], "\n".join(bad)


def test_the_wrong_way_rules_catch_a_wrong_import(tmp_path: Path) -> None:
    """The rules above find a planner import in an autopilot, a socket in the executive, and pass the allowed ones."""
    probe = tmp_path / "probe.py"
    probe.write_text("import socket\nfrom mission import link\nfrom mission.dispatch import Dispatcher\n"
                     "from planner.vocabulary import Task\nfrom dynamics.fdm import Fdm\n", encoding="utf-8")
    assert _wrong_way(probe, AUTOPILOT_FORBIDDEN) == ["probe.py:3 imports mission.dispatch.Dispatcher",
                                                      "probe.py:4 imports planner.vocabulary.Task"]
    assert _wrong_way(probe, SOCKET_MODULES) == ["probe.py:1 imports socket", "probe.py:2 imports mission.link"]
