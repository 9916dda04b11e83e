"""Issue 15 acceptance 2: no plan, table or task event crosses between modules as a dict, Mapping or Any."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mission", "planner", "dynamics", "logs")
# a parameter or function whose name says it is (or returns) a plan, a table or an event
NAMED = re.compile(r"(^|_)(plan|plans|table|tables|event|events)($|_)")
UNTYPED = re.compile(r"\b(dict|Dict|Mapping|MutableMapping|Any|object)\b")

# Where the JSON form is the point: the functions that read or write files (and MCAP, a file edge), each with
# why. "module:function" -> reason.
FILE_EDGES = {
    "mission/qgc.py:write_plan": "a QGroundControl .plan file's JSON (QGC's plan, not avops's)",
    "planner/problem.py:to_table": "the table's JSON form, as table files, the MCAP and the run's cache hold it (FORMULATION.md)",
}


def _public_functions(tree: ast.Module) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    """What another module can call: public functions, and public methods of public classes (not nested ones)."""
    out = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append(node)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            out += [m for m in node.body if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef))]
    return [f for f in out if not f.name.startswith("_")]


def _untyped_signatures(root: Path) -> dict[str, list[str]]:
    """'module:function' -> what of its public signature passes a plan, table or event untyped (or unannotated)."""
    found: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            for node in _public_functions(ast.parse(path.read_text(encoding="utf-8"))):
                where = f"{path.relative_to(root).as_posix()}:{node.name}"
                args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
                for a in args:
                    if NAMED.search(a.arg) and (a.annotation is None or UNTYPED.search(ast.unparse(a.annotation))):
                        found.setdefault(where, []).append(f"{a.arg}: {ast.unparse(a.annotation) if a.annotation else '?'}")
                if NAMED.search(node.name) and node.returns is not None and UNTYPED.search(ast.unparse(node.returns)):
                    found.setdefault(where, []).append(f"-> {ast.unparse(node.returns)}")
    return found


def test_plans_tables_and_events_pass_typed() -> None:
    """Every signature that takes or returns a plan, table or event types it (FleetPlan, Plan, TaskEvent, ...),
    except the file edges FILE_EDGES names with the reason."""
    found = _untyped_signatures(ROOT)
    bad = {k: v for k, v in found.items() if k not in FILE_EDGES}
    assert bad == {}, "type these (or name a file edge with its reason)"
    assert sorted(set(FILE_EDGES) - set(found)) == [], "typed now: remove from the list"


def test_the_signature_check_finds_an_untyped_plan(tmp_path: Path) -> None:
    """A dict plan parameter, a Mapping event, an unannotated table, a function returning Any and a method's dict
    table are found; a FleetPlan parameter and a private function are not."""
    (tmp_path / "mission").mkdir()
    (tmp_path / "mission" / "probe.py").write_text(
        "def a(plan: dict) -> None: ...\ndef b(event: Mapping[str, Any]) -> None: ...\ndef c(table) -> None: ...\n"
        "def read_plan(x: int) -> Any: ...\ndef d(plan: FleetPlan, events: list[TaskEvent]) -> None: ...\n"
        "def _inner(plan: dict) -> None: ...\nclass K:\n    def e(self, table: dict) -> None: ...\n", encoding="utf-8")
    assert _untyped_signatures(tmp_path) == {"mission/probe.py:a": ["plan: dict"], "mission/probe.py:b": ["event: Mapping[str, Any]"],
                                             "mission/probe.py:c": ["table: ?"], "mission/probe.py:read_plan": ["-> Any"],
                                             "mission/probe.py:e": ["table: dict"]}
