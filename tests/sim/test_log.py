"""The MCAP log: contract topics, types and rates, metadata that rebuilds the world,
byte-identical output for the same seed."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipelines.sim import SimConfig, World, simulate_log, swim
from pipelines.sim.messages import TOPICS

RATES = {
    "/front/image/compressed": 6,
    "/down/image/compressed": 15,
    "/front/camera_info": 1,
    "/down/camera_info": 1,
    "/imu/data": 100,
    "/pressure": 10,
    "/sonar/range": 10,
    "/mag": 20,
    "/cmd/action": 6,
    "/onboard/odom": 10,
    "/ground_truth/pose": 100,
}


def _read(path: Path) -> tuple[dict[str, str], Counter[str], dict[str, object], dict]:
    types: dict[str, str] = {}
    counts: Counter[str] = Counter()
    first: dict[str, object] = {}
    times: dict[str, list[int]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            types[channel.topic] = schema.name
            counts[channel.topic] += 1
            first.setdefault(channel.topic, decoded)
            times.setdefault(channel.topic, []).append(message.log_time)
        f.seek(0)
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return types, counts, first, {"times": times, "meta": meta}


def test_every_contract_topic_at_its_rate(short_log: Path) -> None:
    types, counts, first, extra = _read(short_log)
    assert types == {t: typ for t, (typ, _k) in TOPICS.items()}
    seconds = 12.0
    for topic, hz in RATES.items():
        assert counts[topic] == int(round(seconds * hz)), topic
        t = np.array(extra["times"][topic])
        assert np.all(np.diff(t) > 0), f"{topic} stamps not increasing"
        assert np.median(np.diff(t)) == pytest.approx(1e9 / hz, rel=0.01), topic
    img = first["/down/image/compressed"]
    assert img.format == "jpeg" and bytes(img.data[:2]) == b"\xff\xd8"
    act = first["/cmd/action"]
    assert act.source == "expert" and -3 <= act.yaw_class <= 3
    info = first["/front/camera_info"]
    assert (info.width, info.height) == (160, 120) and info.k[0] > 0
    assert first["/imu/data"].linear_acceleration.z == pytest.approx(9.8, abs=1.0)
    assert first["/pressure"].fluid_pressure > 101325 + 1025 * 9.8 * 5


def test_metadata_rebuilds_the_world(short_log: Path, surge_world: World) -> None:
    meta = _read(short_log)[3]["meta"]
    assert {"nav2goal.world", "nav2goal.robot", "nav2goal.sensors", "nav2goal.run"} <= set(meta)
    rebuilt = World.from_metadata(meta)
    assert rebuilt.params == surge_world.params and rebuilt.seed == surge_world.seed
    assert np.array_equal(rebuilt.heights, surge_world.heights)
    front = json.loads(meta["nav2goal.sensors"]["front_json"])
    assert np.allclose(front["R_bc"], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])
    assert float(meta["nav2goal.robot"]["thrust_mps"]) == 0.41


def test_same_seed_same_bytes_different_seed_different_world(
    tmp_path: Path, calm_world: World
) -> None:
    cfg = SimConfig()
    a = swim(calm_world, seed=7, seconds=2.0, out=tmp_path / "a.mcap", config=cfg).path
    b = swim(calm_world, seed=7, seconds=2.0, out=tmp_path / "b.mcap", config=cfg).path
    c = swim(calm_world, seed=8, seconds=2.0, out=tmp_path / "c.mcap", config=cfg).path
    assert a is not None and b is not None and c is not None
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    other = World.from_preset("calm", 8)
    assert not np.array_equal(other.heights, calm_world.heights)
    assert not np.array_equal(other.patch_xy, calm_world.patch_xy)


@pytest.mark.slow
def test_simulate_log_writes_named_file(tmp_path: Path) -> None:
    p = simulate_log(tmp_path, seed=3, minutes=0.02, preset="murky")
    assert p.name == "sim_murky_s3_r00.mcap" and p.stat().st_size > 1000
    with pytest.raises(ValueError, match="minutes"):
        simulate_log(tmp_path, seed=3, minutes=0)
