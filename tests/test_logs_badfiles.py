"""Bad files given to `avops logs`: exit 2 with a message naming the file and what was wrong, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from mcap.writer import Writer

from logs.errors import LogFileError
from logs.reader import MCAP_MAGIC, open_log
from logs.recorder import Recorder

ROOT = Path(__file__).resolve().parents[1]


def _foreign(path: Path) -> Path:
    """A valid MCAP file written by another program: no avops channels."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros1", library="someone-else")
        schema = writer.register_schema("std_msgs/String", "ros1msg", b"string data")
        channel = writer.register_channel("/chatter", "ros1", schema)
        writer.add_message(channel, 1, b"\x05\x00\x00\x00hello", 1)
        writer.finish()
    return path


def _avops_file(path: Path) -> Path:
    with Recorder(path, 1_797_000_000.0) as rec:
        rec.fix("uav1", 0.0, 47.0, 8.0, 100.0)
    return path


def _bytes(data: bytes):
    def make(path: Path) -> Path:
        path.write_bytes(data)
        return path
    return make


def _header_cut(path: Path) -> Path:
    data = _avops_file(path).read_bytes()
    path.write_bytes(data[:20])
    return path


def _directory(path: Path) -> Path:
    path.mkdir()
    return path


CASES = {
    "not MCAP": (_bytes(b"lat,lon\n47.0,8.0\n"), r"not an MCAP file: expected the magic 89 4d 43 41 50 30 0d 0a, found 6c 61 74 2c"),
    "empty": (_bytes(b""), r"empty file, expected an MCAP file"),
    "magic cut short": (_bytes(MCAP_MAGIC[:5]), r"truncated in the header: only 5 bytes of the MCAP magic"),
    "magic only": (_bytes(MCAP_MAGIC), r"truncated in the header: expected a complete header record after the magic, found 0 bytes"),
    "header cut": (_header_cut, r"truncated in the header: expected a complete header record after the magic, found 12 bytes"),
    "foreign MCAP": (_foreign, r"not an avops log: expected avops channels \(/plan, /tasks, /vehicles/<name>/fix, \.\.\.\), found /chatter \(written by 'someone-else'\)"),
    "directory": (_directory, r"expected an MCAP file, found a directory"),
    "missing": (lambda p: p, r"no such file"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_file_is_a_clear_log_file_error(case: str, tmp_path: Path) -> None:
    """The library raises LogFileError (exit code 2) whose message starts with the file name."""
    make, message = CASES[case]
    path = make(tmp_path / "bad.mcap")
    with pytest.raises(LogFileError, match=message) as caught:
        open_log(path)
    assert str(caught.value).startswith(str(path))
    assert caught.value.exit_code == 2


ALL_CASES = ("not MCAP", "empty", "magic only", "header cut", "foreign MCAP")


@pytest.mark.parametrize("command", ["info", "report", "plot", "export"])
def test_every_logs_command_exits_2_on_bad_files(command: str, tmp_path: Path) -> None:
    """info (every kind of bad file) and report, plot, export (two kinds: the checks are shared) exit 2 with `LogFileError: <file>: ...` only."""
    for case in ALL_CASES if command == "info" else ("header cut", "foreign MCAP"):
        make, message = CASES[case]
        folder = tmp_path / case.replace(" ", "_")
        folder.mkdir()
        path = make(folder / "bad.mcap")
        extra = {"plot": ["--out", str(folder / "plots")], "export": ["--topic", "/plan", "--out", str(folder / "x.csv")]}.get(command, [])
        result = subprocess.run([sys.executable, "-m", "mission", "logs", command, str(path), *extra], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert result.returncode == 2, (case, result.stderr)
        assert result.stderr.startswith(f"LogFileError: {path}: "), (case, result.stderr)
        assert "Traceback" not in result.stderr and result.stdout == ""


def test_damage_inside_a_closed_file_is_an_error_not_a_silent_loss(tmp_path: Path) -> None:
    """A whole file (with its summary) whose chunk bytes were altered raises LogFileError when its messages are read."""
    path = tmp_path / "damaged.mcap"
    with Recorder(path, 1_797_000_000.0) as rec:
        for i in range(200):
            rec.fix("uav1", i * 0.1, 47.0 + i * 1e-5, 8.0, 100.0)
    data = bytearray(path.read_bytes())
    start = data.index(b"\x28\xb5\x2f\xfd")  # the first zstd frame: a chunk's compressed records
    data[start + 40:start + 48] = b"\xff" * 8
    path.write_bytes(bytes(data))
    log = open_log(path)
    assert log.complete
    with pytest.raises(LogFileError, match=r"damaged\.mcap: corrupt record after byte \d+"):
        list(log.messages())


def test_recorder_cannot_create_its_file(tmp_path: Path) -> None:
    """A log in a missing folder is a RecordError (exit 2) naming the path."""
    from logs.errors import RecordError

    with pytest.raises(RecordError, match=r"nowhere/run\.mcap: cannot create the log: No such file or directory"):
        Recorder(tmp_path / "nowhere" / "run.mcap", 1_797_000_000.0)


def test_a_file_cut_anywhere_reads_as_a_prefix_or_a_clear_error(tmp_path: Path) -> None:
    """Cut at 60 offsets, a log either gives LogFileError (cut in the header) or a prefix of its messages, never a crash."""
    import random

    whole = tmp_path / "whole.mcap"
    with Recorder(whole, 1_797_000_000.0, flush_interval_s=0.01) as rec:
        for i in range(400):
            rec.fix("uav1", i * 0.1, 47.0 + i * 1e-5, 8.0, 100.0)
            rec.state("uav1", i * 0.1, {"airspeed_m_s": 20.0 + i * 0.01})
            if i % 100 == 0:
                rec.flush()  # several chunks, so cuts fall between and inside them
    data = whole.read_bytes()
    full = [(m.topic, m.log_time_ns, m.data) for m in open_log(whole).messages()]
    assert len(full) == 800 and open_log(whole).info().chunk_count >= 4
    rng = random.Random(5)
    cut_path = tmp_path / "cut.mcap"
    recovered_any = 0
    for cut in sorted(rng.sample(range(1, len(data)), 60)) + [len(data) - 1]:
        cut_path.write_bytes(data[:cut])
        try:
            log = open_log(cut_path)
        except LogFileError as exc:
            assert "truncated in the header" in str(exc)
            continue
        got = [(m.topic, m.log_time_ns, m.data) for m in log.messages()]
        assert got == full[: len(got)]
        info = log.info()
        assert not info.complete and info.missing and info.message_count == len(got)
        recovered_any += bool(got)
    assert recovered_any > 20
