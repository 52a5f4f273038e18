"""Fixtures of the closed-loop tests: a small simulator world (coarse grid, small cameras) and
a lake holding one log recorded in it (front JPEG frames, ground truth, samples, metadata)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from pipelines.closedloop.config import EpisodeConfig
from pipelines.closedloop.missions import Mission
from pipelines.closedloop.reef import ReefEnv, load_world
from pipelines.sim.config import CameraConfig, SimConfig
from pipelines.sim.robot import RobotState
from storage import Lake

WORLD = {"preset": "calm", "seed": 3, "overrides": {"cell_m": 0.25}}
SMALL = SimConfig(front=CameraConfig(width=48, height=36), down=CameraConfig(width=48, height=36))


def mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The metadata records of MCAP log ``path``, by name."""
    with path.open("rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


class BrightSidePolicy:
    """A small vision policy: turn toward the goal, biased toward the brighter image half
    (coarse, so JPEG noise does not flip it). Real image in, distributions out."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        g = np.asarray(goal if goal is not None else (1.0, 0.0), dtype=np.float64)
        bearing = float(np.arctan2(g[1], g[0]))
        half = image.shape[1] // 2
        left, right = image[:, :half].mean(), image[:, half:].mean()
        bias = 1 if left - right > 20 else (-1 if right - left > 20 else 0)
        c = int(np.clip(round(3.8 * bearing) + bias, -3, 3))
        yaw = np.full(7, 0.02)
        yaw[c + 3] = 1.0
        pitch = np.full(7, 0.02)
        pitch[3] = 1.0
        return yaw / yaw.sum(), pitch / pitch.sum()


@pytest.fixture(scope="session")
def world() -> Any:
    return load_world(WORLD["preset"], WORLD["seed"], json.dumps(WORLD["overrides"]))


@pytest.fixture()
def reef(world: Any) -> ReefEnv:
    """Reef without images (for policies that do not look)."""
    return ReefEnv(
        world=world, sim_config=SMALL, config=EpisodeConfig(coral_stride=6), render_images=False
    )


def record_log(
    env: ReefEnv, policy: Any, mission: Mission, lake: Lake, log_id: str
) -> dict[str, Any]:
    """Drive ``policy`` in ``env`` and write what a simulated log's ingest + relabel leave in
    the lake: front JPEG frames, ground truth, samples (one segment) and the world metadata."""
    obs, info = env.reset(seed=0, options={"mission": mission})
    rows: list[dict[str, Any]] = []
    t0 = 1_700_000_000_000_000_000
    k = 0
    while True:
        assert env.state is not None
        s: RobotState = env.state
        ok, jpg = cv2.imencode(".jpg", obs["image"], [int(cv2.IMWRITE_JPEG_QUALITY), 90])
        assert ok
        yp, pp = policy.predict(obs["image"], obs["goal"].astype(np.float64))
        a = np.array([int(np.argmax(yp)), int(np.argmax(pp))])
        rows.append(
            {"t_ns": t0 + int(round(s.t * 1e9)), "k": k, "s": s, "jpg": jpg.tobytes(), "a": a - 3}
        )
        obs, _, term, trunc, info = env.step(a)
        k += 1
        if term or trunc:
            break
    t = [r["t_ns"] for r in rows]
    st = [r["s"] for r in rows]
    h, w = obs["image"].shape[:2]
    q = [(np.cos(x.yaw / 2), 0.0, 0.0, np.sin(x.yaw / 2)) for x in st]  # level swimming
    meta = {"nav2goal.world": env.backend.world.metadata()}
    with lake.transaction() as tx:
        tx.write("logs", log_id, {
            "log_id": [log_id], "source_uri": ["test"], "sha256": ["0"], "bytes": [0],
            "start_ns": [t[0]], "end_ns": [t[-1]], "n_messages": [len(t)], "topics": [[]],
            "status": ["ok"], "warnings": [[]], "pipeline_version": ["test"],
            "ingested_at": [None], "metadata_json": [json.dumps(meta)],
        })  # fmt: skip
        tx.write("frames", log_id, {
            "log_id": [log_id] * len(t), "camera": ["front"] * len(t), "t_ns": t,
            "frame_idx": list(range(len(t))), "width": [w] * len(t), "height": [h] * len(t),
            "encoding": ["jpeg"] * len(t), "image": [r["jpg"] for r in rows],
        })  # fmt: skip
        tx.write("ground_truth", log_id, {
            "log_id": [log_id] * len(t), "t_ns": t, "x": [x.position[0] for x in st],
            "y": [x.position[1] for x in st], "z": [x.position[2] for x in st], "qw": [v[0] for v in q], "qx": [v[1] for v in q],
            "qy": [v[2] for v in q], "qz": [v[3] for v in q],
        })  # fmt: skip
        tx.write("samples", log_id, {
            "log_id": [log_id] * len(t), "t_ns": t, "frame_idx": list(range(len(t))),
            "yaw_class": [int(r["a"][0]) for r in rows], "pitch_class": [int(r["a"][1]) for r in rows],
            "x": [x.position[0] for x in st], "y": [x.position[1] for x in st],
            "z": [x.position[2] for x in st], "yaw": [x.yaw for x in st], "segment_id": [0] * len(t),
        })  # fmt: skip
    return {"info": info, "n": len(t)}


@pytest.fixture(scope="session")
def logged_lake(tmp_path_factory: pytest.TempPathFactory, world: Any) -> dict[str, Any]:
    """A lake with one log of :class:`BrightSidePolicy` flying a 3-waypoint mission."""
    root = Path(tmp_path_factory.mktemp("lake"))
    env = ReefEnv(world=world, sim_config=SMALL, config=EpisodeConfig(coral_stride=6))
    wps = np.array([[44.0, 40.5], [47.0, 43.0], [48.0, 46.5]])
    mission = Mission("log", "waypoints", (40.0, 40.0), 0.0, wps)
    rec = record_log(env, BrightSidePolicy(), mission, Lake(root), "aaaa000000000001")
    return {"root": root, "mission": mission, **rec}
