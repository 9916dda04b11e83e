"""The recorder's writer thread: one queue of records written in order into the MCAP file, chunks closed on a timer, Ctrl-C held back."""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from logs import topics
from logs.errors import RecordError, RecorderClosedError
from logs.files import open_locked
from logs.mcap_writer import McapWriter

logger = logging.getLogger(__name__)

_DRAIN_INTERVAL_S = 0.05  # how often the writer thread takes the queued messages
MAX_QUEUED = 256  # queued messages before a producer writes them itself (Ctrl-C held back): few, so their bytes are still in cache
_FLUSH = "flush"  # queue marker: close the chunk, then release the waiter


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """On the main thread, hold a Ctrl-C back until the block is done, then deliver it.

    Python raises KeyboardInterrupt between any two bytecodes of the main thread; inside the mcap
    writer that can drop a whole chunk (its bytes are taken from the builder before being written).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIG_IGN or SIG_DFL: nothing of Python's to hold back
        yield
        return
    caught: list[Any] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            previous(signal.SIGINT, caught[-1])  # Python's default handler raises KeyboardInterrupt now


class WriterThread:
    """Owns the MCAP file of one recording: its McapWriter, the channels registered in it and the queue of records.

    Producers on any thread append `(channel id, log ns, data, publish ns)` messages to `queue` (deque.append
    is atomic: they never wait for the writer) and other writer calls through `enqueue_op`, so every record
    keeps its order; the thread writes them, closes the chunk every `flush_interval_s` of wall time and at every
    `flush()`, and `close()` writes the summary. An error of the writer is kept and raised to the next caller.
    `accepting` is False once closed or failed (the producers' one check on their hot path); `channels` and
    `schema_of_topic` may be read without the lock (a topic is entered last, once registered).
    """

    def __init__(self, path: Path, chunk_size_bytes: int, flush_interval_s: float, library: str,
                 run_metadata: Mapping[str, str]) -> None:
        self.path = path
        self._flush_interval_s = flush_interval_s
        self._lock = threading.Lock()
        self.channels: dict[str, int] = {}
        self.schema_of_topic: dict[str, str] = {}
        self._schemas: dict[str, int] = {}
        self._counts_by_id: list[int] = [0]
        self._flush_requested = False
        self._urgent = False  # a flush is waited for: the writer thread must not skip its turn
        self._last_drain_s = 0.0
        self._callbacks: list[Callable[[], object]] = []
        self._pending = False
        self._error: BaseException | None = None
        try:
            self._file = open_locked(path)  # a second writer of the same file is refused (OutputError, exit 2)
        except OSError as exc:
            raise RecordError(f"{path}: cannot create the log: {exc.strerror or exc}") from exc
        try:
            self._writer: McapWriter | None = McapWriter(self._file, chunk_size_bytes)
            self._writer.start(profile="", library=library)
            self._writer.add_metadata(topics.RUN_METADATA, dict(run_metadata))
            self._writer.flush()  # a run killed at once still leaves a file that says what it is
        except BaseException:
            self._file.close()
            raise
        self.queue: deque[tuple[Any, ...]] = deque()
        self._wake = threading.Event()
        self._stopping = False
        self.closed = False
        self.accepting = True
        self._thread = threading.Thread(target=self._write_loop, name=f"mcap-writer:{path.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Write what is queued, close the last chunk and write the summary (indexes, statistics); idempotent."""
        if self.closed:
            return
        self.closed = True
        self.accepting = False
        self._stopping = True
        self._wake.set()
        while self._thread.is_alive():
            self._thread.join(0.1)
        with sigint_deferred(), self._lock:
            writer, self._writer = self._writer, None
            if writer is not None:  # the writer thread died on an error: finish here, raising what fails
                try:
                    self._drain(writer)
                    writer.finish()
                finally:
                    self._file.close()
        if self._error is not None:
            raise RecorderClosedError(f"{self.path}: writing failed: {self._error}") from self._error
        logger.debug("closed %s: %d messages", self.path, sum(self._counts_by_id))

    def flush(self, timeout_s: float) -> None:
        """Write what is queued, close the chunk in progress and hand the bytes to the operating system."""
        self.check_open()
        done = threading.Event()
        self.queue.append((None, _FLUSH, done))
        self._urgent = True
        self._wake.set()
        if not done.wait(timeout_s):
            self.check_open()
            raise RecorderClosedError(f"{self.path}: the writer did not flush within {timeout_s} s")

    def message_counts(self) -> dict[str, int]:
        """Messages written so far, per topic (waits until the queued ones are written)."""
        if not self.closed and self._error is None:
            self.flush(10.0)
        with self._lock:
            return {topic: self._counts_by_id[cid] for topic, cid in self.channels.items()}

    def check_open(self) -> None:
        """RecorderClosedError if writing failed or the recording is closed."""
        if self._error is not None:
            raise RecorderClosedError(f"{self.path}: writing failed earlier: {self._error}") from self._error
        if self.closed:
            raise RecorderClosedError(f"{self.path}: the recorder is closed")

    def register(self, topic: str) -> int:
        """The channel id of `topic`, registering it (and its schema, once) at its first message."""
        # registering may close a full chunk: hold Ctrl-C back like any write on the main thread
        with sigint_deferred(), self._lock:
            channel_id = self.channels.get(topic)
            if channel_id is not None:
                return channel_id
            self.check_open()
            writer = self._writer
            assert writer is not None
            schema_name = topics.schema_name_for(topic)
            schema_id = self._schemas.get(schema_name)
            if schema_id is None:
                schema_id = writer.register_schema(schema_name, topics.SCHEMA_ENCODING, topics.schema_bytes(schema_name))
                self._schemas[schema_name] = schema_id
            channel_id = writer.register_channel(topic, topics.MESSAGE_ENCODING, schema_id)
            self.schema_of_topic[topic] = schema_name
            while len(self._counts_by_id) <= channel_id:
                self._counts_by_id.append(0)
            self.channels[topic] = channel_id  # last: other threads read it without the lock
            return channel_id

    def enqueue_op(self, method: str, *args: Any) -> None:
        """Queue a call of the mcap writer's `method` (attachments, metadata) in message order."""
        self.check_open()
        self.queue.append((None, method, args))

    def drain_here(self) -> None:
        """Write the queue on the calling thread (a producer that found it over MAX_QUEUED)."""
        # Producers outrun the writer thread (only when feeding the recorder flat out, never at a
        # run's rates): write the queue on this thread rather than let it grow or hand the GIL to
        # and fro; on the main thread with Ctrl-C held back, as a chunk cut there would be lost.
        with sigint_deferred(), self._lock:
            if self._writer is not None and self._error is None:
                self._drain(self._writer)

    def _write_loop(self) -> None:
        # Writes what producers leave queued and closes chunks on a timer, so a quiet run reaches the
        # disk too. Producers that write the queue themselves do it with Ctrl-C held back on the
        # main thread (sigint_deferred): a KeyboardInterrupt never cuts a record or drops a chunk.
        last_flush = time.monotonic()
        while True:
            self._wake.wait(_DRAIN_INTERVAL_S)
            self._wake.clear()
            stopping = self._stopping
            now = time.monotonic()
            if (not stopping and not self._urgent and now - self._last_drain_s < _DRAIN_INTERVAL_S
                    and now - last_flush < self._flush_interval_s):
                continue  # producers are writing the queue themselves: do not fight them for the GIL
            self._urgent = False
            try:
                with self._lock:
                    writer = self._writer
                    if writer is None:
                        return
                    self._drain(writer)
                    now = time.monotonic()
                    if stopping:
                        self._writer = None
                        try:
                            writer.finish()
                        finally:
                            self._file.close()
                            self._run_callbacks()
                        return
                    if self._flush_requested or self._pending and now - last_flush >= self._flush_interval_s:
                        self._flush_requested = False
                        writer.flush()
                        self._pending = False
                        last_flush = now
                        self._run_callbacks()
            except BaseException as exc:  # kept and raised to the next caller and by close(), never dropped
                logger.exception("writing %s failed", self.path)
                self._error = exc
                self.accepting = False
                return

    def _drain(self, writer: McapWriter) -> None:
        """Write every queued item (under self._lock)."""
        queue, counts = self.queue, self._counts_by_id
        wrote = False
        while queue:
            if writer.add_queued(queue, counts):
                wrote = True
                continue
            item = queue.popleft()
            if item[1] is _FLUSH:  # a flush waiter, released once the chunk is closed
                self._callbacks.append(item[2].set)
                self._flush_requested = True
            else:
                getattr(writer, item[1])(*item[2])
                self._pending = True
        if wrote:
            self._pending = True
        self._last_drain_s = time.monotonic()

    def _run_callbacks(self) -> None:
        callbacks, self._callbacks = self._callbacks, []
        for callback in callbacks:
            callback()
