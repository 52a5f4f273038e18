"""MCAP ingest: every variant gives the same tables, with the values the log holds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import polars as pl
import pytest
from logs import T0, Msg, SampleLog, sample_messages, write_mcap
from mcap_ros2.writer import Writer as Ros2Writer

from pipelines.ingest import IngestConfig, ingest_log
from storage import Lake

EXPECTED = {
    "imu": 20,
    "depth": 5,
    "sonar": 5,
    "mag": 4,
    "cameras": 3,
    "frames": 8,
    "actions": 5,
    "onboard_odom": 5,
    "ground_truth": 5,
}

VARIANTS = {
    "chunked-zstd": {},
    "chunked-lz4": {"compression": "lz4"},
    "chunked-none": {"compression": "none"},
    "unchunked": {"chunked": False},
    "no-index-no-summary-extras": {"index": False, "summary_extras": False},
    "big-chunks": {"chunk_size": 1 << 20},
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_variant_gives_the_same_tables(
    variant: str, sample: SampleLog, tmp_path: Path
) -> None:
    p = write_mcap(tmp_path / f"{variant}.mcap", sample, **VARIANTS[variant])
    r = ingest_log(p, tmp_path / "lake")
    assert r.status == "ok"
    assert r.n_messages == len(sample.messages)
    assert r.rows == EXPECTED
    assert any("'/tf'" in w and "not converted" in w for w in r.warnings)
    lake = Lake(tmp_path / "lake")
    imu = lake.read("imu", r.log_id)
    want = sorted(
        (m.data["header"]["stamp"]["sec"] * 10**9 + m.data["header"]["stamp"]["nanosec"])
        or m.log_time
        for m in sample.by_topic("/imu/data")
    )
    assert imu["t_ns"].to_list() == want


def test_values_follow_the_contract(sample_mcap: Path, sample: SampleLog, tmp_path: Path) -> None:
    r = ingest_log(sample_mcap, tmp_path / "lake")
    lake = Lake(tmp_path / "lake")
    imu = lake.read("imu", r.log_id)
    src = sample.by_topic("/imu/data")
    np.testing.assert_allclose(imu["gx"], [m.data["angular_velocity"]["x"] for m in src])
    np.testing.assert_allclose(imu["az"], [m.data["linear_acceleration"]["z"] for m in src])
    # zero header stamp -> log time; otherwise the stamp
    assert imu["t_ns"][3] == src[3].log_time and imu["t_ns"][0] == src[0].log_time + 1000
    depth = lake.read("depth", r.log_id)
    np.testing.assert_allclose(depth["depth_m"], [0, 1, 2, 3, 4], atol=1e-9)
    sonar = lake.read("sonar", r.log_id)
    assert sonar["valid"].to_list() == [True, False, False, False, True]
    assert math.isinf(sonar["range_m"][2])
    mag = lake.read("mag", r.log_id)
    assert mag.height == 4 and mag["my"].to_list() == [2.2e-5] * 4
    frames = lake.read("frames", r.log_id).sort("camera", "frame_idx")
    front = frames.filter(pl.col("camera") == "front")
    assert front["frame_idx"].to_list() == [0, 1, 2, 3]
    assert set(frames["encoding"]) == {"jpeg"} and set(frames["width"]) == {32}
    src_img = [m.data["data"] for m in sample.by_topic("/front/image/compressed")]
    assert front["image"].to_list() == src_img  # JPEG bytes kept as they are
    cams = lake.read("cameras", r.log_id).sort("camera", "t_ns")
    assert cams["camera"].to_list() == ["down", "front", "front"]
    assert cams["fx"].to_list() == [100.0, 100.0, 110.0]
    assert cams["d"][0].to_list() == [0.1, 0.0, 0.0, 0.0, 0.0]
    act = lake.read("actions", r.log_id)
    assert act["yaw_class"].to_list() == [-2, -1, 0, 1, 2]
    assert set(act["source"]) == {"expert"}
    gt = lake.read("ground_truth", r.log_id)
    assert gt["x"].to_list() == [0.0, 1.0, 2.0, 3.0, 4.0] and set(gt["qw"]) == {1.0}
    row = lake.read("logs", r.log_id).row(0, named=True)
    assert row["status"] == "ok" and row["n_messages"] == len(sample.messages)
    assert json.loads(row["metadata_json"]) == {"nav2goal.world": {"preset": "reef", "seed": "7"}}
    assert "/tf" in row["topics"] and row["start_ns"] == T0


def test_depth_constants_are_configurable(sample_mcap: Path, tmp_path: Path) -> None:
    cfg = IngestConfig(water_density_kg_m3=1000.0, surface_pressure_pa=100000.0)
    r = ingest_log(sample_mcap, tmp_path / "lake", config=cfg)
    d = Lake(tmp_path / "lake").read("depth", r.log_id)
    np.testing.assert_allclose(d["depth_m"], (d["pressure_pa"] - 100000.0) / (1000 * 9.80665))


def test_mcap_ros2_writer_custom_type_and_raw_image(tmp_path: Path) -> None:
    """A log written by mcap_ros2's writer: custom type and a raw Image encoded once to PNG."""
    from logs import ACTION_DEF, header, msgdef

    p = tmp_path / "ros2.mcap"
    img = np.random.default_rng(3).integers(0, 255, (12, 16, 3), dtype=np.uint8)
    with open(p, "wb") as f:
        w = Ros2Writer(f, chunk_size=512)
        s_act = w.register_msgdef("nav2goal_msgs/msg/Action", ACTION_DEF)
        s_img = w.register_msgdef("sensor_msgs/msg/Image", msgdef("sensor_msgs/msg/Image"))
        for i in range(4):
            t = T0 + i * 10**8
            w.write_message(
                "/cmd/action",
                s_act,
                {"header": header(t), "yaw_class": 1, "pitch_class": -1, "source": "policy"},
                log_time=t,
            )
            w.write_message(
                "/front/image_raw",
                s_img,
                {
                    "header": header(t),
                    "height": 12,
                    "width": 16,
                    "encoding": "rgb8",
                    "is_bigendian": 0,
                    "step": 48,
                    "data": img.tobytes(),
                },
                log_time=t,
            )
        w.finish()
    r = ingest_log(p, tmp_path / "lake")
    assert r.rows == {"actions": 4, "frames": 4}
    fr = Lake(tmp_path / "lake").read("frames", r.log_id)
    assert set(fr["camera"]) == {"front"} and set(fr["encoding"]) == {"png"}
    dec = cv2.imdecode(np.frombuffer(fr["image"][0], np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(dec[:, :, ::-1], img)  # lossless, RGB -> BGR handled


def test_json_and_schemaless_channels(tmp_path: Path) -> None:
    log = SampleLog(
        [
            Msg(
                "/imu/data",
                "sensor_msgs/msg/Imu",
                {
                    "header": {"stamp": {"sec": 5, "nanosec": 7}, "frame_id": ""},
                    "angular_velocity": {"x": 1.0, "y": 2.0, "z": 3.0},
                    "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.8},
                },
                T0,
                encoding="json",
            ),
            Msg("mouse", "MouseEvent", {"x": 1}, T0 + 1, encoding="json"),
        ]
    )
    p = write_mcap(tmp_path / "json.mcap", log)
    r = ingest_log(p, tmp_path / "lake")
    assert r.rows == {"imu": 1} and r.n_messages == 2
    imu = Lake(tmp_path / "lake").read("imu", r.log_id)
    assert imu["t_ns"][0] == 5 * 10**9 + 7 and imu["gz"][0] == 3.0


def test_several_candidates_warn_and_guess_nothing(tmp_path: Path) -> None:
    base = [m for m in sample_messages().messages if m.topic == "/imu/data"]
    log = SampleLog(
        [Msg("/imu_a", m.typename, m.data, m.log_time) for m in base]
        + [Msg("/imu_b", m.typename, m.data, m.log_time) for m in base]
    )
    p = write_mcap(tmp_path / "two.mcap", log)
    r = ingest_log(p, tmp_path / "lake")
    assert r.rows == {}
    assert any("/imu_a" in w and "/imu_b" in w and "candidate" in w for w in r.warnings)
    # a single Imu topic on a non-default name is recognised by its type
    p1 = write_mcap(tmp_path / "one.mcap", SampleLog(log.messages[: len(base)]))
    assert ingest_log(p1, tmp_path / "lake").rows == {"imu": len(base)}


def test_imu_in_g_is_scaled(tmp_path: Path) -> None:
    base = [m for m in sample_messages(n_imu=80).messages if m.topic == "/imu/data"]
    g_msgs = []
    for m in base:
        d = dict(m.data)
        d["linear_acceleration"] = {"x": 0.0, "y": 0.0, "z": 1.0}
        g_msgs.append(Msg(m.topic, m.typename, d, m.log_time))
    r = ingest_log(write_mcap(tmp_path / "g.mcap", SampleLog(g_msgs)), tmp_path / "lake")
    imu = Lake(tmp_path / "lake").read("imu", r.log_id)
    np.testing.assert_allclose(imu["az"], 9.80665)
    assert any("looks like g" in w for w in r.warnings)


def test_compressed_image_fast_path_equals_rosbags(sample_mcap: Path) -> None:
    """The direct CDR parse of CompressedImage gives what rosbags' deserialiser gives."""
    from pipelines.ingest.decode import CompressedImageView, make_decoder
    from pipelines.ingest.mcap_source import McapSource

    src = McapSource(sample_mcap)
    try:
        chans = src.channels()
        key = next(k for k, c in chans.items() if c.topic == "/front/image/compressed")
        dec = make_decoder(chans[key])
        raw = next(bytes(d) for k, _t, d in src.messages() if k == key)
    finally:
        src.close()
    fast = dec(raw)
    assert isinstance(fast, CompressedImageView)
    from rosbags.typesys import Stores, get_typestore

    ref = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(raw, "sensor_msgs/msg/CompressedImage")
    assert fast.data == ref.data.tobytes() and fast.format == ref.format
    assert (fast.header.stamp.sec, fast.header.stamp.nanosec) == (
        ref.header.stamp.sec,
        ref.header.stamp.nanosec,
    )
