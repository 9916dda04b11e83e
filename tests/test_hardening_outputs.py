"""Outputs never destroy inputs and are never half-written; MCAP logs have one writer; size limits refuse up front; a damaged table cache is rebuilt."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from logs.recorder import Recorder
from logs.synthetic import make_run

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "demo.toml"


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    from mission.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main([str(a) for a in args])
    out = capsys.readouterr()
    return int(exit_info.value.code or 0), out.out, out.err


# Cases that the code before these checks ran for minutes, or hung on, carry a pytest timeout: they fail
# there instead of stalling the suite, and take no child process here.
REFUSED_AT_ONCE = pytest.mark.timeout(60)


def _log(path: Path, chunk_size_bytes: int = 1024 * 1024) -> Path:
    run = make_run(2, 1, seed=3, rate_hz=2.0, mavlink_rate_scale=0.05)
    with Recorder(path, run.start_unix_s, {"command_line": "outputs test"}, chunk_size_bytes=chunk_size_bytes) as rec:
        run.replay(rec)
    return path


def _log_of(run, path: Path) -> Path:  # type: ignore[no-untyped-def]
    with Recorder(path, run.start_unix_s, {"command_line": "alone"}) as rec:
        run.replay(rec)
    return path


def _scenario(path: Path, targets: int, vehicles: int, samples: int = 1) -> Path:
    lines = ['name = "sized"', "[environment]", f"samples = {samples}", 'method = "model"', "[tasks]",
             "sink = {lat_deg = 47.03, lon_deg = 8.01, alt_m = 700}"]
    for v in range(vehicles):
        lines += ["[[vehicles]]", f'name = "v{v}"', 'aircraft = "c172p"',
                  f"position = {{lat_deg = {46.95 + 0.001 * v:.4f}, lon_deg = 7.95, alt_m = 650}}", "heading_deg = 70"]
    for t in range(targets):
        lines += ["[[targets]]", f'name = "t{t}"',
                  f"position = {{lat_deg = {47.0 + 0.002 * (t % 10):.4f}, lon_deg = {8.0 + 0.003 * (t // 10):.4f}, alt_m = 450}}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ---------------------------------------------------------------------------------------------- outputs and inputs


def test_logs_export_onto_its_own_log_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--out the MCAP itself, or a hard link to it: exit 2 naming both; the log is byte for byte as it was."""
    log = _log(tmp_path / "c.mcap")
    before = log.read_bytes()
    os.link(log, tmp_path / "link.csv")
    for out, fmt in ((log, "csv"), (log, "jsonl"), (tmp_path / "link.csv", "csv")):
        code, _, err = _cli(capsys, "logs", "export", log, "--topic", "/tasks", "--format", fmt, "--out", out)
        assert code == 2, err
        assert f"{out}: the output is the input {log}" in err
        assert log.read_bytes() == before
    assert _listing(tmp_path) == ["c.mcap", "link.csv"]


def test_logs_plot_refuses_to_draw_over_its_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`logs plot` into a folder whose map.png is the log itself (a hard link): exit 2 naming both, the log intact;
    --out an existing file: exit 2."""
    log = _log(tmp_path / "r.mcap")
    before = log.read_bytes()
    (tmp_path / "pics").mkdir()
    os.link(log, tmp_path / "pics" / "map.png")
    code, _, err = _cli(capsys, "logs", "plot", log, "--out", tmp_path / "pics")
    assert code == 2 and f"{tmp_path / 'pics' / 'map.png'}: the output is the input {log}" in err, err
    assert log.read_bytes() == before and _listing(tmp_path / "pics") == ["map.png"]
    code, _, err = _cli(capsys, "logs", "plot", log, "--out", log)
    assert code == 2 and f"--out {log}: expected a directory for the PNG files, found a file" in err, err
    assert log.read_bytes() == before


def test_an_export_that_fails_half_way_leaves_the_old_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A complete log whose third chunk is damaged: the JSONL export fails there (exit 2) and the earlier --out file
    is untouched, with no temporary file left beside it."""
    log = _log(tmp_path / "d.mcap", chunk_size_bytes=2048)
    out = tmp_path / "fix.jsonl"
    code, _, err = _cli(capsys, "logs", "export", log, "--topic", "/vehicles/*/fix", "--format", "jsonl", "--out", out)
    assert code == 0, err
    good = out.read_bytes()
    assert good.count(b"\n") > 10
    from logs.reader import open_log

    assert open_log(log).info().chunk_count > 5
    # zero the compressed bytes of the third chunk: its zstd frame fails once the export is under way
    data = bytearray(log.read_bytes())
    chunks, at = [], 8
    while at + 9 <= len(data) and len(chunks) < 3:
        opcode, length = data[at], int.from_bytes(data[at + 1:at + 9], "little")
        if opcode == 0x06:
            chunks.append((at + 9, length))
        at += 9 + length
    start, length = chunks[2]
    compression_length = int.from_bytes(data[start + 28:start + 32], "little")
    records = start + 32 + compression_length + 8  # after start/end time, size, crc, compression, records length
    data[records:start + length] = bytes(start + length - records)
    log.write_bytes(bytes(data))
    code, _, err = _cli(capsys, "logs", "export", log, "--topic", "/vehicles/*/fix", "--format", "jsonl", "--out", out)
    assert code == 2, err
    assert "corrupt record" in err
    assert out.read_bytes() == good
    assert _listing(tmp_path) == ["d.mcap", "fix.jsonl"]


def test_times_onto_its_scenario_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`avops times S.toml --out S.toml`: exit 2 naming both, before any leg is flown; the scenario is unchanged."""
    scenario = tmp_path / "S.toml"
    scenario.write_bytes(DEMO.read_bytes())
    code, _, err = _cli(capsys, "times", scenario, "--out", scenario)
    assert code == 2, err
    assert f"{scenario}: the output is the input {scenario}" in err
    assert scenario.read_bytes() == DEMO.read_bytes()


def test_plan_import_and_export_refuse_to_overwrite_their_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """plan --out TABLE, import --out one of its files, export into the folder of a plan named like a mission file:
    each exit 2 naming both files, each input unchanged."""
    table = tmp_path / "t.json"
    table.write_bytes((ROOT / "examples" / "paper-case1.json").read_bytes())
    code, _, err = _cli(capsys, "plan", table, "--out", table)
    assert code == 2 and f"{table}: the output is the input {table}" in err, err
    assert table.read_bytes() == (ROOT / "examples" / "paper-case1.json").read_bytes()

    wpl = tmp_path / "uav1.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.0\t8.0\t600\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.01\t8.01\t200\t1\n")
    before = wpl.read_bytes()
    code, _, err = _cli(capsys, "import", wpl, "--out", wpl)
    assert code == 2 and f"{wpl}: the output is the input {wpl}" in err, err
    assert wpl.read_bytes() == before

    code, _, err = _cli(capsys, "times", DEMO, "--out", tmp_path / "demo-table.json")
    assert code == 0, err
    plan = tmp_path / "missions" / "uav1.plan"  # a plan JSON that happens to carry a mission file's name
    plan.parent.mkdir()
    code, _, err = _cli(capsys, "plan", tmp_path / "demo-table.json", "--out", plan)
    assert code == 0, err
    plan_bytes = plan.read_bytes()
    code, _, err = _cli(capsys, "export", plan, "--scenario", DEMO, "--out", plan.parent)
    assert code == 2 and f"{plan}: the output is the input {plan}" in err, err
    assert plan.read_bytes() == plan_bytes
    assert _listing(plan.parent) == ["uav1.plan"]  # refused before any file was written


def test_writes_go_through_a_temporary_file_and_a_rename(tmp_path: Path) -> None:
    """atomic_open: readers see the old file until the new one is whole; an exception leaves the old one and no
    temporary file; the temporary file sits beside the target (one file system: the rename is atomic)."""
    from logs.errors import OutputError
    from logs.files import atomic_open, atomic_write

    target = tmp_path / "out.txt"
    target.write_text("old\n")
    with atomic_open(target, "w") as f:
        f.write("new ")
        assert target.read_text() == "old\n"
        (tmp,) = [p for p in tmp_path.iterdir() if p.name != "out.txt"]
        assert tmp.parent == tmp_path and tmp.name.startswith(".out.txt.") and tmp.name.endswith(".tmp")
        f.write("text\n")
    assert target.read_text() == "new text\n"
    target.chmod(0o600)
    atomic_write(target, "private\n")
    assert target.read_text() == "private\n" and target.stat().st_mode & 0o777 == 0o600  # a replaced file keeps its mode
    with pytest.raises(RuntimeError, match="half way"):
        with atomic_open(target, "w") as f:
            f.write("partial")
            raise RuntimeError("half way")
    assert target.read_text() == "private\n"
    assert _listing(tmp_path) == ["out.txt"]
    with pytest.raises(OutputError, match=r"expected a file to write, found a directory"):
        with atomic_open(tmp_path, "wb"):
            pass


# ---------------------------------------------------------------------------------------------- one MCAP writer


def test_a_second_writer_of_an_mcap_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """While a recorder writes X, a second Recorder(X) and `avops run ... --out X` are refused with exit 2 ("another
    avops is writing X") and the first recording is not disturbed: once closed it is complete, with all its messages."""
    path = tmp_path / "same.mcap"
    run = make_run(2, 1, seed=4, rate_hz=1.0, mavlink_rate_scale=0.05)
    first = Recorder(path, run.start_unix_s, {"command_line": "first"})
    try:
        run.replay(first)
        with pytest.raises(Exception, match=rf"another avops is writing {path}"):
            Recorder(path, run.start_unix_s, {"command_line": "second"})
        code, _, err = _cli(capsys, "run", DEMO, "--out", path)
        assert code == 2, err
        assert f"another avops is writing {path}" in err
        child = subprocess.run([sys.executable, "-c", "import sys; from logs.recorder import Recorder; Recorder(sys.argv[1], 1.8e9)", str(path)],
                               capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert child.returncode != 0 and f"another avops is writing {path}" in child.stderr
    finally:
        first.close()
    from logs.reader import open_log

    info = open_log(path).info()
    assert info.complete and info.message_count == open_log(_log_of(run, tmp_path / "alone.mcap")).info().message_count > 0
    second = Recorder(path, run.start_unix_s, {"command_line": "after"})  # the lock ends with the writer
    second.close()


# ---------------------------------------------------------------------------------------------- limits


@REFUSED_AT_ONCE
def test_times_refuses_200_targets_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """200 targets: exit 2 at once, naming the limit and how to raise it (before: 10.7 GB in 5 minutes)."""
    scenario = _scenario(tmp_path / "big.toml", 200, 4)
    code, _, err = _cli(capsys, "times", scenario, "--out", tmp_path / "t.json")
    assert code == 2, err
    assert f"{scenario}: targets: 200 targets exceed the limit of 40 (AVOPS_LIMITS=targets=200 raises it)" in err
    assert not (tmp_path / "t.json").exists()


@REFUSED_AT_ONCE
def test_samples_beyond_the_limit_are_refused_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--samples 1000000: exit 2 before any leg is timed (before: minutes of work)."""
    code, _, err = _cli(capsys, "times", DEMO, "--samples", "1000000", "--out", tmp_path / "t.json")
    assert code == 2, err
    assert "1,000,000 samples exceed the limit of 1,000 (AVOPS_LIMITS=samples=1000000 raises it)" in err
    assert not (tmp_path / "t.json").exists()


@REFUSED_AT_ONCE
def test_the_legs_estimate_bounds_the_table_and_its_limit_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The up-front estimate is at least the legs build_table times (2 targets x 2 vehicles x 1 sample, flown here);
    30 targets x 40 vehicles are admitted as a scenario, their 8-sample table refused naming `legs` (about 20 M legs,
    some 12 GB), and AVOPS_LIMITS raises it."""
    from logs import limits
    from mission.scenario import load_scenario, table_legs_estimate

    small = _scenario(tmp_path / "small.toml", 2, 2)
    code, _, err = _cli(capsys, "times", small, "--out", tmp_path / "small.json")
    assert code == 0, err
    legs = json.loads((tmp_path / "small.json").read_text())["meta"]["legs"]
    assert legs <= table_legs_estimate(2, 2, 1) == 2 * 2 * 4 * 3 * 2
    big = _scenario(tmp_path / "big.toml", 30, 40, samples=8)
    sc = load_scenario(big)  # admitted: 30 x 40 is within the size limits
    assert (len(sc.targets), len(sc.vehicles)) == (30, 40)
    assert table_legs_estimate(30, 40, 1) <= limits.Limits().legs < table_legs_estimate(30, 40, 8) == 20_088_000
    code, _, err = _cli(capsys, "times", big, "--out", tmp_path / "big.json")
    assert code == 2, err
    assert ("sized: the flight-time table of 30 targets x 40 vehicles x 8 samples: 20,088,000 legs exceed the limit of "
            "5,000,000 (AVOPS_LIMITS=legs=20088000 raises it)") in err
    code, _, err = _cli(capsys, "times", _scenario(tmp_path / "over.toml", 41, 1), "--out", tmp_path / "o.json")
    assert code == 2 and "targets: 41 targets exceed the limit of 40" in err


def test_a_raised_limit_admits_what_the_default_refuses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """AVOPS_LIMITS=targets=41 admits a 41-target scenario that the default refuses; a malformed AVOPS_LIMITS is exit 2 naming it."""
    from mission.scenario import load_scenario

    path = _scenario(tmp_path / "s.toml", 41, 1)
    with pytest.raises(Exception, match=r"targets: 41 targets exceed the limit of 40"):
        load_scenario(path)
    monkeypatch.setenv("AVOPS_LIMITS", "targets=41")
    assert len(load_scenario(path).targets) == 41
    monkeypatch.setenv("AVOPS_LIMITS", "targets=41,planes=3")
    code, _, err = _cli(capsys, "times", path, "--out", tmp_path / "t.json")
    assert code == 2 and "AVOPS_LIMITS: expected NAME=N pairs separated by commas with NAME one of targets, vehicles" in err
    assert "found 'planes=3'" in err


@REFUSED_AT_ONCE
@pytest.mark.parametrize("command", ["times", "plan", "import", "run"])
def test_a_fifo_as_input_is_refused_at_once(tmp_path: Path, command: str, capsys: pytest.CaptureFixture[str]) -> None:
    """A FIFO as the scenario, table or mission file (reading it would wait for a writer forever): exit 2 at once."""
    fifo = tmp_path / "in.fifo"
    os.mkfifo(fifo)
    args = {"times": ["times", fifo, "--out", tmp_path / "t.json"], "plan": ["plan", fifo],
            "import": ["import", fifo, "--out", tmp_path / "m.json"], "run": ["run", fifo, "--out", tmp_path / "r.mcap"]}[command]
    code, _, err = _cli(capsys, *args)
    assert code == 2, err
    assert f"{fifo}: expected a regular file, found a FIFO" in err
    assert _listing(tmp_path) == ["in.fifo"]


# ---------------------------------------------------------------------------------------------- the table cache


def test_a_damaged_table_cache_entry_is_rebuilt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    """A cache entry holding `{}`, cut short, or with its table edited is discarded with a warning naming it, the
    table is timed again (the same as the first time) and the entry rewritten; the scenario is never blamed."""
    from mission.run import RunOptions, _cache_dir, flight_table
    from mission.scenario import load_scenario

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    path = _scenario(tmp_path / "one.toml", 1, 1)
    sc, text, opts = load_scenario(path), path.read_bytes(), RunOptions()
    first = flight_table(sc, opts, text)
    (entry,) = list(_cache_dir().iterdir())
    whole = entry.read_text()
    assert flight_table(sc, opts, text) == first and not caplog.text  # a sound entry is used as it is

    def edited() -> str:
        entry_data = json.loads(whole)
        entry_data["table"]["separation"] = 99.0
        return json.dumps(entry_data)

    for damage in (lambda: "{}", lambda: whole[: len(whole) // 2], edited):
        entry.write_text(damage())
        with caplog.at_level(logging.WARNING, logger="mission.run"):
            again = flight_table(sc, opts, text)
        assert again == first
        assert f"{entry}: damaged table cache entry discarded" in caplog.text
        assert entry.read_text() == whole
        caplog.clear()
