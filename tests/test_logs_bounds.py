"""Bounded reading: crafted MCAP files whose records declare (or decompress to) huge sizes, and inputs that are not regular files."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from logs import topics

ROOT = Path(__file__).resolve().parents[1]
MAGIC = bytes([0x89, 0x4D, 0x43, 0x41, 0x50, 0x30, 0x0D, 0x0A])
GIB = 1 << 30
BLOCK = 128 * 1024  # the largest zstd block


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def _string(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _zstd_zeros(size: int, *, content_size: bool = False) -> bytes:
    """A zstd frame of `size` zero bytes made of RLE blocks (4 bytes per 128 KiB), with no content size in its header
    (or with it): 1 GiB in 32 kB, written by hand so that the test needs no second of compression."""
    frame = bytearray(b"\x28\xb5\x2f\xfd")  # magic
    # frame header descriptor: no checksum, not single-segment, an 8-byte content size or none; 128 KiB window
    frame += bytes([0xC0, 0x38]) + size.to_bytes(8, "little") if content_size else bytes([0x00, 0x38])
    left = size
    while left:
        n = min(BLOCK, left)
        left -= n
        header = int(left == 0) | (1 << 1) | (n << 3)  # last-block flag, block type 1 (RLE), regenerated size
        frame += header.to_bytes(3, "little") + b"\x00"
    return bytes(frame)


def _crafted(path: Path, *, declared: int, data: bytes, compression: str = "zstd", data_length: int | None = None) -> Path:
    """An avops-headed MCAP with one chunk: `declared` uncompressed bytes, `data` as its records; no summary (a killed run)."""
    header = _record(0x01, _string("") + _string(f"{topics.LIBRARY_PREFIX} logs format {topics.FORMAT_VERSION}; crafted"))
    body = struct.pack("<QQQI", 0, 0, declared, 0) + _string(compression)
    body += struct.pack("<Q", len(data) if data_length is None else data_length) + data
    path.write_bytes(MAGIC + header + _record(0x06, body))
    return path


# the CLI in a child, which reports its own peak resident memory on stderr after it ends: VmHWM, the high-water mark
# of this process image (ru_maxrss would carry over the RSS of the pytest process it was forked from)
_MEASURED = (
    "import sys\n"
    "from mission.cli import main\n"
    "try:\n"
    "    main(sys.argv[1:])\n"
    "finally:\n"
    "    hwm = [line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:')]\n"
    "    print('maxrss_kib', hwm[0], file=sys.stderr)\n"
)


def _measured(*args: str, timeout: float = 60.0) -> tuple[subprocess.CompletedProcess[str], float]:
    proc = subprocess.run([sys.executable, "-c", _MEASURED, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    kib = [int(line.split()[1]) for line in proc.stderr.splitlines() if line.startswith("maxrss_kib ")]
    assert kib, proc.stderr
    return proc, kib[-1] / 1024.0


def test_the_zstd_bomb_is_what_it_claims() -> None:
    """The crafted frame really is 1 GiB of zeros (checked on 1 MiB of it: same construction)."""
    import zstandard

    frame = _zstd_zeros(1 << 20)
    assert zstandard.ZstdDecompressor().stream_reader(frame).read(2 << 20) == bytes(1 << 20)
    framed = _zstd_zeros(1 << 20, content_size=True)
    assert zstandard.get_frame_parameters(framed).content_size == 1 << 20
    assert zstandard.ZstdDecompressor().decompress(framed) == bytes(1 << 20)
    assert len(_zstd_zeros(GIB)) == 6 + 4 * (GIB // BLOCK)


def test_logs_info_on_a_chunk_declaring_a_gibibyte_stays_small(tmp_path: Path) -> None:
    """A 33 kB file whose chunk declares (and holds) 1 GiB: refused by the record cap, exit 2, under 200 MB of memory."""
    path = _crafted(tmp_path / "bomb.mcap", declared=GIB, data=_zstd_zeros(GIB))
    assert path.stat().st_size < 40_000
    proc, mib = _measured("logs", "info", str(path))
    assert mib < 200, f"peak {mib:.0f} MiB"
    assert proc.returncode == 2, proc.stderr
    assert "LimitError" in proc.stderr and "1,073,741,824 bytes uncompressed" in proc.stderr
    assert "AVOPS_LIMITS=mcap_record_mib" in proc.stderr and "bomb.mcap" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_chunk_that_decompresses_beyond_its_declared_size_is_cut_there(tmp_path: Path) -> None:
    """Declared 4 KiB, holds 1 GiB: at most the declared size plus one byte is decompressed; the chunk is damage
    (the file reads as a truncated log with no messages), and memory stays under 200 MB."""
    path = _crafted(tmp_path / "liar.mcap", declared=4096, data=_zstd_zeros(GIB))
    proc, mib = _measured("logs", "info", str(path))
    assert mib < 200, f"peak {mib:.0f} MiB"
    assert proc.returncode == 0, proc.stderr
    assert "INCOMPLETE" in proc.stdout and "messages: 0 in 0 chunks" in proc.stdout
    assert "are an incomplete record and were skipped" in proc.stdout


def test_a_frame_header_that_contradicts_the_chunk_is_not_trusted(tmp_path: Path) -> None:
    """Declared 4 KiB, the zstd frame's own header says (and holds) 1 GiB: a one-shot decompress would allocate what
    the frame says, so this chunk is decompressed in bounded steps; a cut log, under 200 MB."""
    path = _crafted(tmp_path / "framed.mcap", declared=4096, data=_zstd_zeros(GIB, content_size=True))
    proc, mib = _measured("logs", "info", str(path))
    assert mib < 200, f"peak {mib:.0f} MiB"
    assert proc.returncode == 0, proc.stderr
    assert "INCOMPLETE" in proc.stdout and "messages: 0 in 0 chunks" in proc.stdout


def test_a_length_field_beyond_the_file_allocates_nothing(tmp_path: Path) -> None:
    """A chunk whose data length says 2**60 bytes (the file has 100): no MemoryError, a truncated log."""
    from logs.reader import open_log

    path = _crafted(tmp_path / "long.mcap", declared=16, data=b"x" * 16, compression="", data_length=1 << 60)
    info = open_log(path).info()
    assert not info.complete and info.message_count == 0 and info.chunk_count == 0


def test_an_honest_chunk_under_the_cap_still_reads(tmp_path: Path) -> None:
    """The bounded decompression gives the same records as mcap's own: one message of a crafted chunk reads back."""
    from logs.reader import open_log

    schema = _record(0x03, struct.pack("<H", 1) + _string(topics.schema_name_for(topics.LOG)) + _string("jsonschema") + _string("{}"))
    channel = _record(0x04, struct.pack("<HH", 1, 1) + _string(topics.LOG) + _string("json") + struct.pack("<I", 0))
    payload = b'{"level": "info", "message": "hi", "time_s": 1.0}'
    message = _record(0x05, struct.pack("<HIQQ", 1, 0, 5, 5) + payload)
    inner = schema + channel + message
    import zstandard

    data = zstandard.ZstdCompressor().compress(inner)
    header = _record(0x01, _string("") + _string(f"{topics.LIBRARY_PREFIX} crafted"))
    body = struct.pack("<QQQI", 5, 5, len(inner), zlib.crc32(inner)) + _string("zstd") + struct.pack("<Q", len(data)) + data
    path = tmp_path / "ok.mcap"
    path.write_bytes(MAGIC + header + _record(0x06, body))
    log = open_log(path)
    assert [(m.topic, m.log_time_ns, m.data["message"]) for m in log.messages()] == [(topics.LOG, 5, "hi")]


def test_the_record_cap_is_raised_by_avops_limits(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 2 MiB chunk is refused under AVOPS_LIMITS=mcap_record_mib=1 and read under the default (its zeros are
    233,017 empty records of opcode 0, which readers skip)."""
    from logs.errors import LimitError
    from logs.reader import open_log

    size = 9 * 233_017  # just over 2 MiB: opcode (1 byte) and length (8 bytes) per empty record
    path = _crafted(tmp_path / "two.mcap", declared=size, data=_zstd_zeros(size))
    monkeypatch.setenv("AVOPS_LIMITS", "mcap_record_mib=1")
    with pytest.raises(LimitError, match=r"two\.mcap: the chunk after byte \d+: declares 2,097,153 bytes uncompressed, above the limit of 1,048,576"):
        open_log(path).info()
    monkeypatch.setenv("AVOPS_LIMITS", "mcap_record_mib=one")
    with pytest.raises(LimitError, match=r"AVOPS_LIMITS: mcap_record_mib: expected an integer >= 1, found 'one'"):
        open_log(path).info()
    monkeypatch.delenv("AVOPS_LIMITS")
    info = open_log(path).info()
    assert info.chunk_count == 1 and info.message_count == 0


def _cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    from mission.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
    return int(exit_info.value.code or 0), capsys.readouterr().err


_LOGS_COMMANDS = (["logs", "info"], ["logs", "report"], ["logs", "export", "--topic", "/tasks", "--out"])


@pytest.mark.timeout(60)  # the code before this check waited for a writer on the FIFO forever
@pytest.mark.parametrize("kind", ["fifo", "directory", "device"])
def test_logs_commands_refuse_inputs_that_are_not_regular_files(tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    """A FIFO (opening it would block until a writer comes), a directory or /dev/zero (endless) as the log: exit 2
    at once, naming it and what it is."""
    path, found = {"fifo": (tmp_path / "pipe.mcap", "a FIFO"), "directory": (tmp_path, "a directory"),
                   "device": (Path("/dev/zero"), "a character device")}[kind]
    if kind == "fifo":
        os.mkfifo(path)
    for command in _LOGS_COMMANDS:
        args = [*command[:2], str(path), *command[2:]] + ([str(tmp_path / "x.csv")] if command[-1] == "--out" else [])
        code, err = _cli(capsys, *args)
        assert code == 2, (args, err)
        assert f"{path}: expected an MCAP file, found {found}" in err
    assert not (tmp_path / "x.csv").exists()
