"""Pins what a user of the `avops` CLI reads: every --help within 80 columns and in one form of flags, names in
`avops plan`, `avops aircraft` at 80 columns, --version and a bare `avops`, readable numbers in logs."""

from __future__ import annotations

import json
import re
from importlib.metadata import version
from pathlib import Path

import pytest
import typer

from logs.reader import open_log
from logs.recorder import Recorder
from tests.plans import flat_table, named_plan
from mission.cli import COMMAND_MODULES, main, register
from mission.cliapp import app

ROOT = Path(__file__).resolve().parents[1]


def run_cli(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as info:
        main(list(args))
    out, err = capsys.readouterr()
    return info.value.code, out, err


def commands() -> dict[tuple[str, ...], object]:
    """Every command and group of the app by its path, e.g. ("logs", "report")."""
    register([])
    root = typer.main.get_command(app)
    found: dict[tuple[str, ...], object] = {(): root}

    def walk(group: object, path: tuple[str, ...]) -> None:
        for name, cmd in group.commands.items():
            found[path + (name,)] = cmd
            if hasattr(cmd, "commands"):  # a group (typer carries its own copy of click's classes)
                walk(cmd, path + (name,))

    walk(root, ())
    return found


OPTION_LINE = re.compile(r"^  (--[\w-]+)(?: <([^>]+)>)?(?:\s|$)")


def helps(capsys: pytest.CaptureFixture) -> dict[tuple[str, ...], str]:
    """The --help text of every command and group."""
    out = {}
    for path in commands():
        code, text, err = run_cli(capsys, *path, "--help")
        assert code == 0 and not err, (path, err)
        out[path] = text
    return out


def option_blocks(text: str) -> dict[str, tuple[str | None, str]]:
    """flag -> (its value tag as shown, e.g. "auto|yes|no", None for a switch; its whole help entry)."""
    blocks: dict[str, tuple[str | None, str]] = {}
    lines = text.splitlines()
    for k, line in enumerate(lines):
        m = OPTION_LINE.match(line)
        if m:
            rest = []
            for nxt in lines[k + 1:]:
                if not nxt.startswith("    ") or OPTION_LINE.match(nxt):
                    break
                rest.append(nxt.strip())
            blocks[m.group(1)] = (m.group(2), " ".join([line[m.end():].strip(), *rest]))
    return blocks


def test_every_help_fits_80_columns_and_says_what_it_takes(capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """With COLUMNS=80 each --help is at most 80 columns; switches carry no `<bool>` tag, required options say [required],
    a docstring's `[l, m, u]` is printed, and no option lists its values in its help while taking any string."""
    monkeypatch.setenv("COLUMNS", "80")
    paths = commands()
    assert {p[0] for p in paths if p} == set(COMMAND_MODULES)
    for path, text in helps(capsys).items():
        wide = [line for line in text.splitlines() if len(line) > 80]
        assert not wide, (path, wide)
        assert "<bool>" not in text, path
        blocks = option_blocks(text)
        for param in paths[path].params:
            if param.param_type_name == "option" and param.required:
                assert "[required]" in blocks[param.opts[0]][1], (path, param.opts)
        for flag, (tag, help_text) in blocks.items():
            if tag is not None and "|" not in tag:
                assert not re.search(r"\w \| \w", help_text), (path, flag, "list the values as choices")
    code, out, _ = run_cli(capsys, "times", "--help")
    assert "triangles [l, m, u] in seconds" in out


def test_flags_have_one_form_everywhere(capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """A flag name takes the same form in every command (a switch, the same kind of value, the same choices: --seed
    <int> everywhere, --formulation and --solver their choices); durations are `--…-s`; --on-ground auto|yes|no
    and --attack-end auto|terminate|loiter (default auto) on dispatch and export."""
    monkeypatch.setenv("COLUMNS", "80")
    forms: dict[str, dict[tuple[str, ...], tuple[str | None, str]]] = {}
    for path, text in helps(capsys).items():
        for flag, block in option_blocks(text).items():
            forms.setdefault(flag, {})[path] = block
    assert "--timeout" not in forms and set(forms["--timeout-s"]) == {("dispatch",), ("batch",)}
    # two flags name different things in different commands: export's --format is a comma-separated list of
    # formats, logs export's one of csv|jsonl; import's --vehicle a name per file, dispatch's NAME=ADDRESS
    differ = {"--format": {"str", "csv|jsonl"}, "--vehicle": {"name", "name=address"}}
    for flag, where in forms.items():
        tags = {tag for tag, _ in where.values()}
        assert tags == differ.get(flag, tags) and (flag in differ or len(tags) == 1), (flag, where)  # one form
        # the tag is a kind (int, float, str, path) or the choices, never a Python type such as list[str] or click's
        # "int range"
        assert all(tag is None or re.fullmatch(r"[a-z=]+|[a-z0-9-]+(\|[a-z0-9-]+)+", tag) for tag in tags), (flag, tags)
    for flag, choices in (("--on-ground", "auto|yes|no"), ("--attack-end", "auto|terminate|loiter")):
        assert set(forms[flag]) == {("dispatch",), ("export",)}
        for path, (tag, help_text) in forms[flag].items():
            assert tag == choices and "[default: auto]" in help_text, (flag, path)
    assert forms["--solver"][("run",)][0] == forms["--solver"][("plan",)][0] == "cbc|highs|bonmin"
    assert forms["--formulation"][("plan",)][0] == "paper|fast"
    assert {path: tag for path, (tag, _) in forms["--seed"].items()} == {
        path: "int" for path in (("batch",), ("plan",), ("run",), ("scenario", "generate"), ("times",), ("vehicle",))}
    assert forms["--method"][("run",)][0] == forms["--method"][("times",)][0] == "model|simulate"


ARGUMENT_LINE = re.compile(r"^  ([A-Z][A-Z_]*) <([^>]+)>(\.\.\.)?(?:\s|$)")


def test_arguments_are_tagged_with_their_kind(capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every argument shows its kind as an option does (`<path>`, `<str>`), a variadic one followed by `...`: import's
    `FILES <path>...`, not typer's Python type `<list[Path]>`."""
    monkeypatch.setenv("COLUMNS", "80")
    paths = commands()
    tags: dict[tuple[tuple[str, ...], str], str] = {}
    for path, text in helps(capsys).items():
        section = text.split("\nArguments:\n", 1)[1].split("\n\n", 1)[0] if "\nArguments:\n" in text else ""
        for line in section.splitlines():
            m = ARGUMENT_LINE.match(line)
            if m:
                tags[path, m.group(1)] = m.group(2) + (m.group(3) or "")
    assert set(tags) == {(path, param.metavar) for path, cmd in paths.items() for param in cmd.params
                         if param.param_type_name == "argument"}
    assert tags[("import",), "FILES"] == "path..." and tags[("aircraft",), "NAME"] == "str"
    assert {tag for (path, _), tag in tags.items() if path != ("import",)} <= {"path", "str"}, tags


def test_bare_avops_prints_help_and_version_prints_version(capsys: pytest.CaptureFixture) -> None:
    code, out, err = run_cli(capsys)
    assert code == 0 and out.startswith("Usage: avops [OPTIONS] COMMAND") and "Commands:" in out and not err
    listed = [line.split()[0] for line in out.split("Commands:\n", 1)[1].splitlines() if line.startswith("  ")]
    # by name, as click lists commands (not in the order their modules registered); batch-run is batch's own, hidden
    assert listed == sorted(set(COMMAND_MODULES) - {"batch-run"})
    code, out, _ = run_cli(capsys, "--version")
    assert (code, out) == (0, f"avops {version('avops')}\n")


def test_plan_prints_names_where_the_table_has_them(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    """Names from the table's meta (as `avops times` writes them), numbers without; `fuzzy [l, m, u]` whole."""
    table = json.loads((ROOT / "examples" / "paper-case1.json").read_text())
    code, out, err = run_cli(capsys, "plan", str(ROOT / "examples" / "paper-case1.json"))
    assert code == 0, err
    assert re.search(r"│ 1 +│ +\+0", out) and "fuzzy [l, m, u]" in out and "uav1" not in out
    table["meta"] = {**table.get("meta", {}), "vehicles": [{"name": f"hawk{k}"} for k in range(1, table["vehicles"] + 1)],
                     "targets": ["depot"] * table["targets"]}
    (tmp_path / "named.json").write_text(json.dumps(table))
    code, out, err = run_cli(capsys, "plan", str(tmp_path / "named.json"))
    assert code == 0, err
    routes = out[out.index("Vehicle routes"):out.index("Task times")]
    assert [f"hawk{k}" in routes for k in range(1, table["vehicles"] + 1)] == [True] * table["vehicles"]
    assert " depot @ " in routes and re.search(r"│ depot +│ classify +│ hawk\d", out)


def test_plan_prints_the_names_avops_times_wrote(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    """As a user goes: `avops times examples/demo.toml --out T`, then `avops plan T` names the demo's vehicles and targets."""
    from mission.scenario import load_scenario

    code, _, err = run_cli(capsys, "times", str(ROOT / "examples" / "demo.toml"), "--out", str(tmp_path / "t.json"))
    assert code == 0, err
    code, out, err = run_cli(capsys, "plan", str(tmp_path / "t.json"))
    assert code == 0, err
    scen = load_scenario(ROOT / "examples" / "demo.toml")
    routes = out[out.index("Vehicle routes"):out.index("Task times")]
    first_cells = [line.split("│")[1].strip() for line in routes.splitlines() if line.startswith("│")]
    assert [c for c in first_cells if c] == [v.name for v in scen.vehicles]  # (a wrapped row continues with an empty cell)
    rows = [[c.strip() for c in line.split("│")[1:4]] for line in out[out.index("Task times"):].splitlines() if line.startswith("│")]
    assert {r[0] for r in rows} - {""} == {t.name for t in scen.targets} and {r[2] for r in rows} - {""} <= {v.name for v in scen.vehicles}


def test_aircraft_fits_80_columns(capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    """One column per aircraft, one row per figure, within 80 columns; --json as before (figures by aircraft)."""
    from dynamics.aircraft import aircraft_names, performance

    monkeypatch.setenv("COLUMNS", "80")
    code, out, _ = run_cli(capsys, "aircraft")
    assert code == 0 and max(len(line) for line in out.splitlines()) <= 80
    header = next(line for line in out.splitlines() if "c172p" in line)
    assert header.split() == aircraft_names()
    row = next(line for line in out.splitlines() if line.strip().startswith("cruise TAS m/s"))
    assert row.split()[3:] == [f"{performance(n).cruise_tas_m_s:.1f}" for n in aircraft_names()]
    code, out, _ = run_cli(capsys, "aircraft", "--json")
    assert code == 0 and list(json.loads(out)) == aircraft_names()


def test_log_numbers_are_readable_and_tables_named_like_their_plans(tmp_path: Path) -> None:
    """The plan's log line shows makespan 214.0305 s (the attachment keeps every digit); the replan's table is table-r1.json."""
    path = tmp_path / "r.mcap"
    table = flat_table(1, 1)
    plan = named_plan({"makespan": 100.0 + 114.0305 + 1e-13}, ["uav1"], [])
    with Recorder(path, 1_797_000_000.0) as rec:
        rec.table(table, 0.0)
        rec.plan(plan, 1.0, "initial")
        rec.table(table, 50.0)
        rec.plan(plan, 51.0, "vehicle lost")
    log = open_log(path)
    assert sorted(a.name for a in log.attachments()) == ["plan-r1.json", "plan.json", "table-r1.json", "table.json"]
    lines = [m.data["message"] for m in log.messages() if m.topic == "/log"]
    assert "plan r0 (initial): status optimal, makespan 214.0305 s" in lines
    assert json.loads(next(a for a in log.attachments() if a.name == "plan.json").data)["makespan"] == plan.plan.makespan
