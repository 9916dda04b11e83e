"""Names are identifiers, and every file avops writes under a name stays inside the folder it was told to write into."""

from __future__ import annotations

import re
from pathlib import Path

from mission.errors import UsageError

# a name becomes a file name, a MCAP topic segment and a log line: no separators, no leading dot, no spaces
NAME_RE = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,63}")
NAME_EXPECTED = "a name of 1 to 64 letters, digits, '-', '_' or '.', not starting with '.'"


def name_problem(name: object) -> str | None:
    """None if `name` is a valid name, else 'expected ..., found ...'."""
    if isinstance(name, str) and NAME_RE.fullmatch(name):
        return None
    return f"expected {NAME_EXPECTED}, found {name!r}"


def output_path(folder: str | Path, name: str, suffix: str = "", what: str = "name") -> Path:
    """`folder`/`name``suffix`, refused (UsageError, exit 2, naming `what`) unless `name` is a valid name and the
    file resolves inside `folder` (no separator, no '..', no symbolic link leading out of it)."""
    problem = name_problem(name)
    if problem is not None:
        raise UsageError(f"{what}: {problem}")
    base = Path(folder)
    path = base / f"{name}{suffix}"
    if path.parent != base or path.resolve().parent != base.resolve():
        raise UsageError(f"{what}: expected a file inside {base}, found {path} resolving to {path.resolve()}")
    return path
