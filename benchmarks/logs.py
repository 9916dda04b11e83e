"""Speed of the MCAP recorder and reader against the bare mcap writer and reader, and the cost of recording a 10-vehicle run."""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

# Run as `python benchmarks/logs.py`, this file's folder comes first on sys.path and its name would
# hide the `logs` package: drop the folder before importing.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

from mcap.reader import make_reader  # noqa: E402
from mcap.stream_reader import StreamReader  # noqa: E402
from mcap.records import Message  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402

from logs import topics  # noqa: E402
from logs.reader import open_log  # noqa: E402
from logs.recorder import Recorder  # noqa: E402
from logs.synthetic import make_run  # noqa: E402


class NullRecorder:
    """Takes the recorder's calls and does nothing: the baseline of the run-cost measurement."""

    def __getattr__(self, name: str):
        return lambda *args, **kwargs: None


def _hot_calls(n: int):
    """The first n fix/state/mavlink calls of a 10-vehicle, 5-target run (avops vehicle rates and sizes)."""
    run = make_run(10, 5, seed=1)
    calls = [c for c in run.calls if c.method in ("fix", "state", "mavlink")][:n]
    return run, calls


class Clock:
    """Wall and CPU seconds of a block (CPU: this process, all threads; other engineers' load does not count)."""

    def __enter__(self) -> "Clock":
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall_s = time.perf_counter() - self.wall0
        self.cpu_s = time.process_time() - self.cpu0


def bench_writer(path_ours: Path, path_bare: Path, run, calls) -> tuple[Clock, Clock, int, float]:
    """Clocks of our Recorder (from values) and of the bare mcap Writer (the same JSON bytes); messages, mean bytes."""
    rec = Recorder(path_ours, run.start_unix_s)
    # each call site bound beforehand, as a vehicle link calls rec.fix(...) directly; the bare
    # writer's loop below likewise gets its channel ids and bytes ready-made
    sites = [(getattr(rec, c.method), c.args) for c in calls]
    with Clock() as ours:
        for method, args in sites:
            method(*args)
        rec.close()
    # the very bytes our recorder wrote, on the same channels and schemas, for the bare writer
    log = open_log(path_ours)
    messages = [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in log.messages(decode=False)]
    with Clock() as bare:
        with open(path_bare, "wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            writer.start()
            schema_ids: dict[str, int] = {}
            channel_ids: dict[str, int] = {}
            for topic in dict.fromkeys(m[0] for m in messages):
                name = topics.schema_name_for(topic)
                if name not in schema_ids:
                    schema_ids[name] = writer.register_schema(name, "jsonschema", topics.schema_bytes(name))
                channel_ids[topic] = writer.register_channel(topic, "json", schema_ids[name])
            for topic, log_time_ns, publish_time_ns, data in messages:
                writer.add_message(channel_ids[topic], log_time_ns, data, publish_time_ns)
            writer.finish()
    assert len(messages) == len(calls)
    return ours, bare, len(messages), statistics.fmean(len(m[3]) for m in messages)


def bench_reader(path: Path) -> tuple[Clock, Clock, Clock, int]:
    """Clocks of our reader (decoded JSON), of mcap's StreamReader and of mcap's seeking reader (raw bytes)."""
    with Clock() as ours:
        n_ours = sum(1 for _ in open_log(path).messages())
    with Clock() as stream, open(path, "rb") as f:
        n_stream = sum(1 for r in StreamReader(f).records if isinstance(r, Message))
    with Clock() as seek, open(path, "rb") as f:
        n_seek = sum(1 for _ in make_reader(f).iter_messages())
    assert n_ours == n_stream == n_seek, (n_ours, n_stream, n_seek)
    return ours, stream, seek, n_ours


def bench_run_cost(path: Path, mission_s: float, speedup: float, pairs: int) -> tuple[float, float, int, float]:
    """CPU share of the wall time that recording takes in a paced 10-vehicle run: (share, wall s, messages, msg/s).

    The replay runs without and with recording, `pairs` times in turn; the lowest share is kept
    (other work on the machine only ever inflates CPU time).
    """
    run = make_run(10, 5, seed=2)
    best = None
    for _ in range(pairs):
        results = {}
        for name in ("null", "recorder"):
            cpu0, wall0 = time.process_time(), time.perf_counter()
            if name == "null":
                count = run.replay(NullRecorder(), speedup=speedup, until_s=mission_s)
            else:
                with Recorder(path, run.start_unix_s, {"command_line": "benchmarks/logs.py"}) as rec:
                    count = run.replay(rec, speedup=speedup, until_s=mission_s)
            results[name] = (time.process_time() - cpu0, time.perf_counter() - wall0, count)
        cpu_null, _, _ = results["null"]
        cpu_rec, wall_rec, count = results["recorder"]
        share = (cpu_rec - cpu_null) / wall_rec
        if best is None or share < best[0]:
            best = (share, wall_rec, count, count / wall_rec)
    assert best is not None
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--messages", type=int, default=100_000, help="messages for the writer/reader comparison")
    parser.add_argument("--repeat", type=int, default=5, help="paired writer/reader rounds")
    parser.add_argument("--mission-s", type=float, default=180.0, help="mission seconds of the paced 10-vehicle run")
    parser.add_argument("--pairs", type=int, default=2, help="paced runs without and with recording, per speedup (best kept)")
    parser.add_argument("--speedup", type=float, action="append", help="speedups of the paced run (default 10, 20 and 30)")
    args = parser.parse_args(argv)
    speedups = args.speedup or [10.0, 20.0, 30.0]
    run, calls = _hot_calls(args.messages)
    with tempfile.TemporaryDirectory() as tmp:
        rounds = []
        for _ in range(args.repeat):
            w_ours, w_bare, n, size = bench_writer(Path(tmp) / "ours.mcap", Path(tmp) / "bare.mcap", run, calls)
            r_ours, r_stream, r_seek, _ = bench_reader(Path(tmp) / "ours.mcap")
            rounds.append((w_ours, w_bare, r_ours, r_stream, r_seek))

        def rate(i: int, cpu: bool) -> float:
            return max(n / (r[i].cpu_s if cpu else r[i].wall_s) for r in rounds)

        def ratio(i: int, j: int, cpu: bool) -> float:
            return statistics.median((r[j].cpu_s / r[i].cpu_s) if cpu else (r[j].wall_s / r[i].wall_s) for r in rounds)

        print(f"messages: {n:,} fix/state/MAVLink of a 10-vehicle run, mean {size:.0f} bytes of JSON, zstd chunks; "
              f"{args.repeat} paired rounds; msg/s per CPU second (best), ratios the median of rounds (wall-clock ratio after /)")
        print(f"writer: recorder {rate(0, True):,.0f} msg/s (from values, JSON-encoding included), bare mcap Writer "
              f"{rate(1, True):,.0f} msg/s (the same bytes): {ratio(0, 1, True):.0%} / {ratio(0, 1, False):.0%}")
        print(f"reader: ours {rate(2, True):,.0f} msg/s (JSON decoded), bare mcap StreamReader {rate(3, True):,.0f} msg/s (bytes): "
              f"{ratio(2, 3, True):.0%} / {ratio(2, 3, False):.0%}; mcap seeking reader {rate(4, True):,.0f} msg/s")
        for speedup in speedups:
            share, wall, count, rate = bench_run_cost(Path(tmp) / "run.mcap", args.mission_s, speedup, args.pairs)
            print(
                f"10-vehicle run, {args.mission_s:.0f} s of mission at {speedup:g}x ({wall:.1f} s wall, {count:,} messages, {rate:,.0f} msg/s): "
                f"recording costs {share:.1%} of the wall time ({share * wall / count * 1e6:.1f} us CPU per message; best of {args.pairs})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
