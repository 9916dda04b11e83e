"""`avops vehicle` bad input: exit code 2 and a message naming the option, what was expected and what was found."""

from __future__ import annotations

import subprocess
import sys

import pytest

BASE = ["--lat-deg", "47", "--lon-deg", "8", "--alt-m", "1000", "--heading-deg", "0"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--signing-key", "abc"], "LinkAddressError: --signing-key: expected 64 hexadecimal digits, found 'abc'"),
        (["--listen", "serial:x"], "VehicleInputError: --listen: expected tcp:HOST:PORT or udp:HOST:PORT, found 'serial:x'"),
        (["--connect", "udpin:1:2"], "--connect: expected udpout:HOST:PORT or tcp:HOST:PORT, found 'udpin:1:2'"),
        (["--speedup", "0"], "VehicleInputError: --speedup: expected a factor in [0.01, 10000], found 0.0"),
        (["--loss", "1.5"], "--loss: expected a probability in [0, 1), found 1.5"),
        (["--aircraft", "c172"], "did you mean 'c172p'?"),
    ],
)
def test_bad_options_exit_2_naming_the_option(args: list[str], message: str) -> None:
    """Each bad option is refused before anything starts, with exit code 2 and no traceback."""
    out = subprocess.run([sys.executable, "-m", "mission", "vehicle", *BASE, *args], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert message in out.stderr
    assert "Traceback" not in out.stderr and out.stdout == ""
