"""Ingest throughput vs raw mcap reading of the same image-heavy MCAP, in one run.

Writes (in a temp dir) a ROS 2 MCAP of 640x480 random-texture JPEG frames (front 6 Hz, down
15 Hz; a few JPEGs encoded once with OpenCV and reused), IMU 100 Hz, pressure, sonar, mag 20 Hz,
odometry, ground truth and actions; then times, interleaved ``--repeat`` times with the log in
the page cache, every import done and dirty pages flushed before each timed step, (a) iterating
every message with mcap's reader (its defaults; also once with CRC checks, which ingest always
does) and (b) ``ingest_log`` into a fresh lake, and prints MB/s, msg/s, the median ratio with
its spread, and peak RSS.

    .venv/bin/python bench/bench_ingest.py [--mb 200] [--repeat 5] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipelines.ingest import IngestConfig, ingest_log  # noqa: E402

_STORE = get_typestore(Stores.ROS2_HUMBLE)
_ACTION = (
    "std_msgs/Header header\nint8 yaw_class\nint8 pitch_class\nstring source\n" + "=" * 80 + "\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n" + "=" * 80 + "\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)


def _def(t: str) -> str:
    return (
        _ACTION if t == "nav2goal_msgs/msg/Action" else _STORE.generate_msgdef(t, ros_version=2)[0]
    )


def _jpegs(n: int, seed: int = 0) -> list[bytes]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        base = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
        img = cv2.resize(base, (640, 480), interpolation=cv2.INTER_CUBIC)
        img = cv2.add(img, rng.integers(0, 40, img.shape, dtype=np.uint8))
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(bytes(buf))
    return out


def write_log(path: Path, target_mb: float) -> int:
    """Write the benchmark log; returns the number of messages."""
    jpgs = _jpegs(48)
    t0 = 1_700_000_000_000_000_000
    per_s = 21 * float(np.mean([len(j) for j in jpgs]))  # JPEG bytes per second of log
    seconds = int(target_mb * 1e6 / per_s) + 1
    rates = {  # topic: (type, Hz)
        "/front/image/compressed": ("sensor_msgs/msg/CompressedImage", 6),
        "/down/image/compressed": ("sensor_msgs/msg/CompressedImage", 15),
        "/imu/data": ("sensor_msgs/msg/Imu", 100),
        "/pressure": ("sensor_msgs/msg/FluidPressure", 10),
        "/sonar/range": ("sensor_msgs/msg/Range", 10),
        "/mag": ("sensor_msgs/msg/MagneticField", 20),
        "/onboard/odom": ("nav_msgs/msg/Odometry", 10),
        "/ground_truth/pose": ("geometry_msgs/msg/PoseStamped", 100),
        "/cmd/action": ("nav2goal_msgs/msg/Action", 6),
    }
    enc = {t: serialize_dynamic(t, _def(t))[t] for t, _ in rates.values()}
    n = 0
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="nav2goal-bench")
        chans = {}
        for topic, (typ, _hz) in rates.items():
            sid = w.register_schema(typ, "ros2msg", _def(typ).encode())
            chans[topic] = w.register_channel(topic, "cdr", sid)
        events = sorted(
            (t0 + int(k * 1e9 / hz), topic)
            for topic, (_typ, hz) in rates.items()
            for k in range(seconds * hz)
        )
        z9, z36 = [0.0] * 9, [0.0] * 36
        v = {"x": 0.1, "y": 0.2, "z": 9.8}
        q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        for i, (t, topic) in enumerate(events):
            h = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "base_link"}
            typ = rates[topic][0]
            if typ.endswith("CompressedImage"):
                m = {"header": h, "format": "jpeg", "data": jpgs[i % len(jpgs)]}
            elif typ.endswith("Imu"):
                m = {
                    "header": h,
                    "orientation": q,
                    "orientation_covariance": z9,
                    "angular_velocity": v,
                    "angular_velocity_covariance": z9,
                    "linear_acceleration": v,
                    "linear_acceleration_covariance": z9,
                }
            elif typ.endswith("FluidPressure"):
                m = {"header": h, "fluid_pressure": 120000.0, "variance": 0.0}
            elif typ.endswith("Range"):
                m = {
                    "header": h,
                    "radiation_type": 0,
                    "field_of_view": 0.5,
                    "min_range": 0.1,
                    "max_range": 10.0,
                    "range": 3.0,
                }
            elif typ.endswith("MagneticField"):
                m = {"header": h, "magnetic_field": v, "magnetic_field_covariance": z9}
            elif typ.endswith("Odometry"):
                m = {
                    "header": h,
                    "child_frame_id": "b",
                    "pose": {"pose": {"position": v, "orientation": q}, "covariance": z36},
                    "twist": {"twist": {"linear": v, "angular": v}, "covariance": z36},
                }
            elif typ.endswith("PoseStamped"):
                m = {"header": h, "pose": {"position": v, "orientation": q}}
            else:
                m = {"header": h, "yaw_class": 1, "pitch_class": 0, "source": "expert"}
            w.add_message(chans[topic], log_time=t, data=enc[typ](m), publish_time=t)
            n += 1
        w.finish()
    return n


def raw_read(path: Path, validate_crcs: bool = False) -> tuple[float, float, int]:
    """Wall and CPU seconds to iterate every message with mcap's reader (chunks decompressed,
    each message's bytes in hand), and the count."""
    _settle()
    t, c = time.perf_counter(), time.process_time()
    n = 0
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=validate_crcs)
        for _schema, _channel, _message in reader.iter_messages(log_time_order=False):
            n += 1
    return time.perf_counter() - t, time.process_time() - c, n


def timed_ingest(log: Path, lake: Path) -> tuple[float, float, Any]:
    """Wall and CPU seconds (all threads) of one ``ingest_log`` of ``log`` into a fresh lake
    (removed after), and its result."""
    shutil.rmtree(lake, ignore_errors=True)
    _settle()
    t, c = time.perf_counter(), time.process_time()
    r = ingest_log(log, lake, config=IngestConfig(force=True))
    s, cpu = time.perf_counter() - t, time.process_time() - c
    shutil.rmtree(lake, ignore_errors=True)
    return s, cpu, r


def _settle() -> None:
    """Flush dirty pages (the log just written, the last lake) before a timed step, so no
    step pays for another's write-back."""
    os.sync()


def _rss_child(log: Path, lake: Path) -> None:
    """Ingest in a fresh process and print its peak RSS (MiB) before and after."""
    before = _vm_hwm_mib()
    ingest_log(log, lake, config=IngestConfig(force=True))
    print(f"{before:.0f} {_vm_hwm_mib():.0f}")


def _vm_hwm_mib() -> float:
    """Peak resident set of this process image (VmHWM; ru_maxrss survives exec on Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return float(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peak_rss(log: Path, lake: Path) -> tuple[float, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--rss-child", str(log), str(lake)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    return float(out[-2]), float(out[-1])


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--rss-child":
        _rss_child(Path(sys.argv[2]), Path(sys.argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0, help="log size to generate (MB)")
    ap.add_argument("--keep", type=Path, default=None, help="folder to keep the log and lake in")
    ap.add_argument("--repeat", type=int, default=5, help="interleaved timing runs")
    args = ap.parse_args()
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="bench-ingest-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        log = tmp / "bench.mcap"
        t = time.perf_counter()
        n = write_log(log, args.mb)
        mb = log.stat().st_size / 1e6
        print(f"wrote {log} : {mb:.1f} MB, {n:,} messages in {time.perf_counter() - t:.1f} s")
        # warm-up on a small log: imports and type registration are once per process, not per MB
        warm = tmp / "warm.mcap"
        write_log(warm, 2)
        timed_ingest(warm, tmp / "warm-lake")
        raw_read(log)  # the log in the page cache for both contenders
        raws, crcs, ings, ratios, raw_cpu, ing_cpu = [], [], [], [], [], []
        r = None
        for i in range(args.repeat):  # interleaved (order alternating): the same machine load
            if i % 2:
                ing_s, ing_c, r = timed_ingest(log, tmp / "lake")
            raw_s, raw_c, raw_n = raw_read(log)
            assert raw_n == n
            if not i % 2:
                ing_s, ing_c, r = timed_ingest(log, tmp / "lake")
            assert r is not None and r.status == "ok" and r.n_messages == n, r
            crcs.append(raw_read(log, validate_crcs=True)[0])
            raws.append(raw_s)
            ings.append(ing_s)
            raw_cpu.append(raw_c)
            ing_cpu.append(ing_c)
            ratios.append(raw_s / ing_s)
        raw_s, crc_s, ing_s, raw_c, ing_c = (
            statistics.median(x) for x in (raws, crcs, ings, raw_cpu, ing_cpu)
        )
        print(f"{args.repeat} interleaved runs, medians:")
        print(f"{'':34s}{'seconds':>9s}{'MB/s':>9s}{'msg/s':>11s}{'CPU s':>8s}")
        for name, sec, cpu in (
            ("mcap raw iteration", raw_s, f"{raw_c:8.2f}"),
            ("mcap raw iteration, CRCs checked", crc_s, ""),
            ("ingest (to Parquet)", ing_s, f"{ing_c:8.2f}"),
        ):
            print(f"{name:34s}{sec:9.2f}{mb / sec:9.0f}{n / sec:11,.0f}{cpu}")
        print(
            f"ratio ingest / raw read speed: median {statistics.median(ratios):.2f} "
            f"(min {min(ratios):.2f}, max {max(ratios):.2f}; target >= 0.5)"
        )
        print(f"ratio vs the CRC-checking raw read: {crc_s / ing_s:.2f}")
        print(
            f"CPU seconds ratio (raw / ingest, all threads; what one free core would give): "
            f"{raw_c / ing_c:.2f}"
        )
        print(
            "per run (raw s / ingest s): "
            + ", ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(raws, ings, strict=True))
        )
        assert r is not None
        print(f"rows: {r.rows}")
        small = tmp / "small.mcap"
        write_log(small, max(10.0, args.mb / 8))
        for name, path in (("this log", log), ("a log 1/8 its size", small)):
            before, after = peak_rss(path, tmp / "rss-lake")
            size = path.stat().st_size / 1e6
            print(
                f"peak RSS of an ingest-only process, {name} ({size:.0f} MB): {after:.0f} MiB "
                f"({after - before:.0f} MiB above the {before:.0f} MiB after imports)"
            )

    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
