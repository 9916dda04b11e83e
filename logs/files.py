"""Safe files: outputs renamed into place when whole, outputs that are inputs refused, non-regular inputs refused, MCAP logs under a lock.

It lives in logs/ because logs is the lowest package both mission/ and logs/ may import (logs never imports mission).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from logs.errors import InputFileError, OutputError

PathLike = str | os.PathLike[str]


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def require_regular(path: PathLike, what: str = "") -> Path:
    """`path`, unless it exists and is not a regular file (symlinks followed): InputFileError (exit 2) for a FIFO, a
    directory, a device. Checked with stat before any open: opening a FIFO for reading would block. A missing file
    is left to the reader, whose own error says what the file was for."""
    p = Path(path)
    label = f"{what}: " if what else ""
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        return p
    except OSError as exc:
        raise InputFileError(f"{label}{p}: cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise InputFileError(f"{label}{p}: expected a regular file, found {_kind(mode)}")
    return p


def check_output(output: PathLike, *inputs: PathLike | None) -> None:
    """OutputError (exit 2) when `output` is a directory or the same file as one of `inputs` (after resolving links:
    os.path.samefile). Called before a command's work, so that nothing is computed for an output it cannot write."""
    out = Path(output)
    if out.is_dir():
        raise OutputError(f"{out}: expected a file to write, found a directory")
    if not out.exists():
        return  # a file that does not exist yet cannot be an input
    for inp in inputs:
        if inp is None:
            continue
        with contextlib.suppress(OSError):
            if os.path.samefile(out, inp):
                raise OutputError(f"{out}: the output is the input {inp}: writing it would destroy the input; choose another output")


def _open_temp(path: Path) -> tuple[Path, int]:
    # a unique name in the same directory (os.replace is atomic only within one file system); O_EXCL so that two
    # writers never share a temporary file; mode 0o666 so that the umask decides, as for a plain open()
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
        except FileExistsError:
            continue
    raise OutputError(f"{path}: cannot create a temporary file beside it")


@contextlib.contextmanager
def atomic_open(path: PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """A file object writing to a temporary file beside `path`, renamed onto `path` when the block ends without an
    exception (readers see the old file or the whole new one, never half); on an exception the temporary file is
    removed and `path` is left as it was. `mode` is "w" or "wb"; `kwargs` go to open() (encoding, newline)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', found {mode!r}")
    p = Path(os.path.realpath(path))  # through a symlink: its target is replaced, not the link
    if p.is_dir():
        raise OutputError(f"{path}: expected a file to write, found a directory")
    if mode == "w":
        kwargs.setdefault("encoding", "utf-8")
    try:
        tmp, fd = _open_temp(p)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        with contextlib.suppress(FileNotFoundError):
            os.fchmod(fd, stat.S_IMODE(os.stat(p).st_mode))  # a file replaced keeps its permissions (a private plan stays private)
        with os.fdopen(fd, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())  # the rename must not land before the data
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
        raise


def atomic_write(path: PathLike, data: str | bytes) -> None:
    """Write `data` (text as UTF-8, or bytes) to `path` through atomic_open."""
    with atomic_open(path, "wb") as f:
        f.write(data.encode("utf-8") if isinstance(data, str) else data)


def open_locked(path: PathLike) -> IO[bytes]:
    """`path` opened for writing in place (it is emptied) under an exclusive flock held until it is closed: a second
    writer is refused with OutputError (exit 2) before the file is touched; OSError when it cannot be opened. MCAP
    logs are written this way (not renamed into place) so that a killed run leaves everything up to its last closed
    chunk."""
    p = Path(path)
    if p.is_dir():
        raise OutputError(f"{p}: expected a file to write, found a directory")
    # no O_TRUNC before the lock; O_NONBLOCK: a FIFO without a reader fails at once instead of hanging.
    # OSError (a missing folder, no permission) goes to the caller, which says what the file was for
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0), 0o666)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputError(f"{p}: expected a regular file to write, found {_kind(os.fstat(fd).st_mode)}")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise _busy(p) from None
            raise OutputError(f"{p}: cannot lock: {exc.strerror or exc}") from None
        os.ftruncate(fd, 0)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "wb")
    except BaseException:
        os.close(fd)
        raise


def _busy(path: Path) -> OutputError:
    return OutputError(f"another avops is writing {path}: wait for it to end or choose another output")


def refuse_busy(path: PathLike) -> None:
    """OutputError (exit 2) when another process holds the writer's lock of `path` (a run recording that MCAP): lets a
    command refuse at its start rather than after its table and plan; open_locked is what guarantees it."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return
    try:
        if stat.S_ISREG(os.fstat(fd).st_mode):
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                raise _busy(Path(path)) from None
    finally:
        os.close(fd)
