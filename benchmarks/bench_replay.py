"""Replay throughput (decode + detection + PnP + control + writing) and peak memory vs log length.

Usage::

    .venv/bin/python benchmarks/bench_replay.py [--repeats 3] [--log datasets/grasp-stack4/recording.mcap]

1. Throughput: ``uamtool.replay.run.replay`` of the shipped grasp recording (640x480 mono8 at
   25 Hz, rendered by the simulator), camera frames per second, median and spread over the
   repeats; in the same run a raw ``AnyReader`` pass over the same file (every message, raw bytes)
   for the ratio.
2. Memory: the recording's messages looped (times shifted) into a 1-minute and a 5-minute MCAP,
   each replayed in a child process; peak RSS (``ru_maxrss``) of each.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def raw_pass(log: Path) -> tuple[int, float]:
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    frames = 0
    with AnyReader([log]) as r:
        for conn, _, _ in r.messages():
            frames += conn.topic == "/uam/camera/image_raw"
    return frames, time.perf_counter() - t0


def loop_log(src: Path, dst: Path, seconds: float) -> None:
    """Copy ``src``'s messages, shifted in time, until ``seconds`` of log (header stamps left as recorded + shift)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=True)]
    span = msgs[-1][1] - msgs[0][1] + 10_000_000
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="bench_replay")
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {ch.topic: w.register_channel(ch.topic, ch.message_encoding, schema_ids[ch.schema_id])
                    for ch in summary.channels.values()}
        k = 0
        while k * span < seconds * 1e9:
            for topic, t, data in msgs:
                tt = t + k * span
                if tt - msgs[0][1] >= seconds * 1e9:
                    break
                w.add_message(channels[topic], log_time=tt, data=data, publish_time=tt)
            k += 1
        w.finish()


CHILD = """
import resource, sys, time
from uamtool.replay.run import replay
t0 = time.perf_counter()
r = replay(sys.argv[1], sys.argv[2], topic_map=sys.argv[3])
print(r.frames, time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", type=Path, default=Path("datasets/grasp-stack4/recording.mcap"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-memory", action="store_true")
    args = ap.parse_args()
    from uamtool.replay.run import replay

    topics = args.log.parent / "topics.toml"
    fps, raw = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeats):
            r = replay(args.log, Path(tmp) / f"run{i}", topic_map=topics)
            fps.append(r.frames / r.wall_s)
            n, dt = raw_pass(args.log)
            raw.append(n / dt)
        print(f"replay of {args.log} ({r.frames} frames 640x480), {args.repeats} repeats")
        print("| pass | camera frames/s, median (min-max) |")
        print("|---|---|")
        print(f"| `replay` (decode + detect + PnP + control + write) | {statistics.median(fps):.0f} ({min(fps):.0f}-{max(fps):.0f}) |")
        print(f"| raw `AnyReader.messages()` over the same file | {statistics.median(raw):.0f} ({min(raw):.0f}-{max(raw):.0f}) |")
        print(f"ratio replay / raw read: {statistics.median(fps) / statistics.median(raw):.2f}")
        if args.no_memory:
            return
        print("| log | frames | peak RSS (MiB) | wall (s) | frames/s |")
        print("|---|---|---|---|---|")
        for minutes in (1, 5):
            log = Path(tmp) / f"loop{minutes}.mcap"
            loop_log(args.log, log, 60.0 * minutes)
            out = subprocess.run([sys.executable, "-c", CHILD, str(log), str(Path(tmp) / f"m{minutes}"), str(topics)],
                                 capture_output=True, text=True, check=True).stdout.split()
            frames, wall, rss_kib = int(out[0]), float(out[1]), int(out[2])
            print(f"| {minutes} min | {frames} | {rss_kib / 1024:.1f} | {wall:.1f} | {frames / wall:.0f} |")


if __name__ == "__main__":
    main()
