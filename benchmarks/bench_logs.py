"""Log I/O benchmark (issue 6): LogSource read throughput vs a raw AnyReader pass, and peak memory vs log length.

Usage::

    .venv/bin/python benchmarks/bench_logs.py                       # 60 s log for throughput, 1 & 5 min for memory
    .venv/bin/python benchmarks/bench_logs.py --quick               # 10 s / 0.5 & 2.5 min (smoke run)
    .venv/bin/python benchmarks/bench_logs.py --all-formats         # memory on .bag and sqlite3 copies too
    .venv/bin/python benchmarks/bench_logs.py --out results.json

What it does:

1. Writes a 640x480 mono8 recording at 25 Hz with uamtool's McapRecorder (IMU 200 Hz, mocap 100 Hz,
   joints 50 Hz, ground truth, commands and control state, as the simulator writes them; zstd
   chunks). The image is a smooth scene with moving squares and sensor noise of ±3 grey levels.
2. Throughput, best of 3, same file, same process: (a) raw ``AnyReader.messages()`` over every
   message (no deserialisation); (b) ``AnyReader`` + ``deserialize`` of every message + image
   reshape; (c) ``open_log(...).frames()`` (deserialise, decode, associate pose/IMU/joints/
   ground truth/commands). Reported as camera frames/s and the ratio (c)/(a).
3. Peak memory: a child process replays a 1-minute and a 5-minute log (``frames()``), and its
   peak RSS (``ru_maxrss``) is compared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def scene(k: int, rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    img = base.copy()
    x = 100 + (k * 3) % 400
    img[200:280, x: x + 80] = 20
    img[220:260, x + 20: x + 60] = 235
    img = img.astype(np.int16) + rng.integers(-3, 4, size=img.shape, dtype=np.int16)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_log(path: Path, duration_s: float, width: int = 640, height: int = 480) -> dict[str, int]:
    from uamtool.geometry import make_transform, rpy_to_matrix
    from uamtool.io.logs import McapRecorder, topics

    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:height, 0:width]
    base = (60 + 120 * xx / width + 40 * yy / height).astype(np.uint8)
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    t0 = 1_000_000_000
    n_imu = int(duration_s * 200)
    with McapRecorder(path) as rec:
        for i in range(n_imu):  # 5 ms ticks: IMU every tick, mocap every 2, joints every 4, camera every 8
            stamp = t0 + i * 5_000_000
            t = stamp / 1e9
            log = stamp + 2_000_000
            rec.imu(log, [0.01 * np.sin(t), 0.02, 0.03], [0.0, 0.0, 9.81], stamp_ns=stamp)
            if i % 2 == 0:
                T = make_transform(rpy_to_matrix([0.05 * np.sin(t), 0.02, 0.1 * t]), [np.sin(t), 0.5, 1.0])
                rec.pose(log, T, stamp_ns=stamp)
                rec.pose(log, T, topic=topics.GROUNDTRUTH_BASE, stamp_ns=stamp)
            if i % 4 == 0:
                rec.joint_state(log, 0.1 * np.arange(6) * np.sin(t), np.zeros(6), stamp_ns=stamp)
            if i % 8 == 0:
                k = i // 8
                rec.image(log, scene(k, rng, base), stamp_ns=stamp)
                rec.camera_info(log, K, np.zeros(5), width=width, height=height, stamp_ns=stamp)
                rec.pose(log, make_transform(np.eye(3), [1.0, 0.5, 0.0]), topic=topics.groundtruth_object("target"),
                         stamp_ns=stamp)
                rec.command(log + 1_000_000, np.r_[0.01, 0.0, 0.0, 0.1, np.zeros(6)], stamp_ns=stamp)
                rec.json(log + 1_000_000, {"k": k, "stack": "4", "e_p_norm": 0.1})
        counts = rec.counts
    return counts


def raw_pass(path: Path) -> tuple[float, int]:
    from rosbags.highlevel import AnyReader

    t = time.perf_counter()
    n = 0
    with AnyReader([path]) as r:
        for _ in r.messages():
            n += 1
    return time.perf_counter() - t, n


def deserialize_pass(path: Path) -> tuple[float, int]:
    from rosbags.highlevel import AnyReader

    t = time.perf_counter()
    n = 0
    with AnyReader([path]) as r:
        for c, _, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            if c.msgtype == "sensor_msgs/msg/Image":
                m.data.reshape(m.height, m.width)
            n += 1
    return time.perf_counter() - t, n


def source_pass(path: Path) -> tuple[float, int]:
    from uamtool.io.logs import open_log

    t = time.perf_counter()
    n = 0
    with open_log(path) as src:
        for f in src.frames():
            assert f.image is not None and f.T_world_body is not None
            n += 1
    assert src.summary.frames_used == src.summary.frames_total
    return time.perf_counter() - t, n


def child_peak_rss(path: Path, raw: bool = False) -> tuple[float, int, float]:
    """Replay ``path`` in a child process (``raw``: a plain AnyReader pass); its peak RSS (MiB), frames/messages
    and seconds."""
    body = ("from rosbags.highlevel import AnyReader\n"
            "with AnyReader([Path(%r)]) as r:\n"
            "    for _ in r.messages(): n += 1\n" if raw else
            "from uamtool.io.logs import open_log\n"
            "with open_log(%r) as s:\n"
            "    for f in s.frames(): n += 1\n") % str(path)
    code = ("import sys, time, resource; from pathlib import Path; sys.path.insert(0, %r)\n"
            "import uamtool.io.logs, rosbags.highlevel\n"
            "t = time.perf_counter(); n = 0\n" + body +
            "print(n, time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n") % str(ROOT)
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    return int(out[2]) / 1024.0, int(out[0]), float(out[1])


def throughput(folder: Path, thr_s: float, res: dict[str, object]) -> None:
    """Write a ``thr_s`` log and time the three passes over it (best of 3)."""
    p = folder / "throughput.mcap"
    t = time.perf_counter()
    counts = write_log(p, thr_s)
    res["write_s"] = time.perf_counter() - t
    frames = counts["/uam/camera/image_raw"]
    res["throughput_log"] = {"duration_s": thr_s, "frames": frames, "messages": sum(counts.values()),
                             "bytes": p.stat().st_size}
    raw = min(raw_pass(p)[0] for _ in range(3))
    des = min(deserialize_pass(p)[0] for _ in range(3))
    src = min(source_pass(p)[0] for _ in range(3))
    res["throughput_frames_per_s"] = {"anyreader_raw": frames / raw, "anyreader_deserialize": frames / des,
                                      "logsource_frames": frames / src}
    res["ratio_logsource_over_raw"] = raw / src
    res["ratio_logsource_over_deserialize"] = des / src
    p.unlink()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="short logs (10 s, 0.5 and 2.5 min)")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    ap.add_argument("--memory-only", action="store_true", help="skip the throughput part")
    ap.add_argument("--all-formats", action="store_true",
                    help="measure peak memory on ROS 1 .bag and ROS 2 sqlite3 copies too (converted with rosbags)")
    ap.add_argument("--dir", type=Path, help="folder for the logs (default: a temporary folder, removed)")
    args = ap.parse_args()
    thr_s, mem_min = (10.0, (0.5, 2.5)) if args.quick else (60.0, (1.0, 5.0))
    tmp = tempfile.TemporaryDirectory(dir=args.dir) if args.dir is None or args.dir.exists() else None
    folder = Path(tmp.name) if tmp else args.dir
    res: dict[str, object] = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
                              "python": platform.python_version()}
    try:
        if not args.memory_only:
            throughput(folder, thr_s, res)
        mem: dict[str, dict[str, object]] = {}
        formats = ["mcap", "ros1", "sqlite3"] if args.all_formats else ["mcap"]
        for minutes in mem_min:
            q = folder / f"mem_{minutes}.mcap"
            write_log(q, minutes * 60.0)
            for fmt in formats:
                if fmt == "mcap":
                    target = q
                else:
                    from uamtool.io.logs import convert_log

                    target = convert_log(q, folder / (f"mem_{minutes}.bag" if fmt == "ros1" else f"mem_{minutes}_db"),
                                         fmt)
                rss, n, secs = child_peak_rss(target)
                raw_rss = child_peak_rss(target, raw=True)[0]
                size = (target.stat().st_size if target.is_file()
                        else sum(f.stat().st_size for f in target.iterdir()))
                mem.setdefault(fmt, {})[f"{minutes:g} min"] = {"frames": n, "peak_rss_mib": rss, "seconds": secs,
                                                               "anyreader_raw_peak_rss_mib": raw_rss, "bytes": size}
                if target != q:
                    shutil.rmtree(target) if target.is_dir() else target.unlink()
            q.unlink()
        res["peak_memory"] = mem
        res["peak_memory_ratio_long_over_short"] = {
            fmt: m[f"{mem_min[1]:g} min"]["peak_rss_mib"] / m[f"{mem_min[0]:g} min"]["peak_rss_mib"]  # type: ignore[operator]
            for fmt, m in mem.items()}
    finally:
        if tmp:
            tmp.cleanup()
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
