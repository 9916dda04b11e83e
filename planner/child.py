"""A call run in a forked child process, its result pickled back: CBC's hot-started solves (which can crash) and a run's replans (beside which the run's event loop goes on); and the kernel's promise that a child dies with its parent, for every process avops starts."""

from __future__ import annotations

import contextlib
import ctypes
import faulthandler
import logging
import os
import pickle
import select
import signal
import sys
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["ChildCall", "die_with_parent", "in_child"]

_PR_SET_PDEATHSIG = 1
# loaded once here: a preexec_fn (between fork and exec) should do as little as it can
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


class ChildCall:
    """`call()` started in a forked child (Linux, macOS): the child has the parent's memory as it was, so the call
    needs no pickling, only its result does. The child dies with the parent (a killed avops leaves none running)
    and leaves without the parent's exit handlers. `ready` reads what has come without blocking; `result` waits
    for the rest; every way out reaps the child."""

    def __init__(self, call: Callable[[], Any]) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        r, w = os.pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: call, write, leave without running the parent's exit handlers
            code = 1
            try:
                os.close(r)
                if not die_with_parent(parent):
                    os._exit(1)
                faulthandler.disable()  # a crash here is expected and handled: no traceback dump on stderr
                data = pickle.dumps(call())
                view = memoryview(data)
                while view:
                    view = view[os.write(w, view):]
                code = 0
            finally:
                os._exit(code)
        os.close(w)
        self.pid, self._fd = pid, r
        self._chunks: list[bytes] = []
        self._finished = False  # the child closed its end: it wrote everything and is exiting
        self._status: int | None = None

    def ready(self, timeout_s: float = 0.0) -> bool:
        """Read what the child has written within `timeout_s`; True once it has written everything."""
        deadline = time.perf_counter() + timeout_s
        while not self._finished and self._fd >= 0:
            left = max(0.0, deadline - time.perf_counter())
            if not select.select([self._fd], [], [], left)[0]:
                break
            chunk = os.read(self._fd, 1 << 20)
            if chunk:
                self._chunks.append(chunk)
            else:
                self._finished = True
        return self._finished

    def result(self, timeout_s: float) -> Any:
        """The call's result, waiting up to `timeout_s` more; None if the child died, raised or ran past it (then
        killed). Ctrl-C while waiting kills the child and propagates."""
        try:
            self.ready(timeout_s)
        finally:
            self._reap()
        status = self._status
        if not self._finished or status is None or not os.WIFEXITED(status) or os.WEXITSTATUS(status) != 0 or not self._chunks:
            how = ("overran its limit" if not self._finished or status is None else f"died of signal {os.WTERMSIG(status)}"
                   if os.WIFSIGNALED(status) else f"exited with {os.WEXITSTATUS(status)}")
            log.warning("child process %s: no result", how)
            return None
        return pickle.loads(b"".join(self._chunks))

    def kill(self) -> None:
        """Stop the child now (nothing of it is kept)."""
        self._reap()

    def _reap(self) -> None:
        if self._fd < 0:
            return
        os.close(self._fd)
        self._fd = -1
        if not self._finished:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)
        _, self._status = os.waitpid(self.pid, 0)


def in_child(call: Callable[[], Any], timeout_s: float) -> Any:
    """call() in a forked child process, its result pickled back; None if the child died or ran past timeout_s
    (then killed)."""
    return ChildCall(call).result(timeout_s)


def die_with_parent(parent_pid: int, sig: signal.Signals = signal.SIGKILL) -> bool:
    """Linux: the kernel sends `sig` to this process when the thread that started it ends (PR_SET_PDEATHSIG), so a
    killed avops leaves nothing running; elsewhere nothing. False when the parent `parent_pid` is gone already
    (it died before that took hold). Safe in a preexec_fn."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    return os.getppid() == parent_pid
