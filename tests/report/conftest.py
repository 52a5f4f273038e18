"""Fixtures of the report tests: a lake with every section's data, written for real."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "flows"))

from sample_logs import write_sensor_log  # noqa: E402

from pipelines.ingest import ingest_log  # noqa: E402
from storage import Lake  # noqa: E402

#: the smoothed poses are the ground truth shifted by this (the frames' origins differ)
OFFSET = np.array([3.0, -2.0, 0.0])
NOISE_M = 0.05


def _circle(t_s: np.ndarray) -> np.ndarray:
    return np.stack([10 * np.cos(0.1 * t_s), 10 * np.sin(0.1 * t_s), -5 - 0.01 * t_s], axis=1)


@pytest.fixture(scope="session")
def report_lake(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, float]:
    """(lake, log_id, expected ATE RMSE m): an ingested log plus VO, poses, ground truth,
    a training run and closed-loop episodes."""
    root = tmp_path_factory.mktemp("report")
    log = write_sensor_log(root / "inbox" / "a.mcap", seed=7, seconds=6.0)
    lake_dir = root / "lake"
    log_id = ingest_log(log, lake_dir).log_id
    lake = Lake(lake_dir)
    t0 = int(lake.read("imu", log_id)["t_ns"].min())
    rng = np.random.default_rng(0)
    t_gt = t0 + np.arange(600, dtype=np.int64) * 10_000_000
    gt = _circle((t_gt - t0) / 1e9)
    quat = {"qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}
    lake.write_partition(
        "ground_truth", log_id,
        {"log_id": [log_id] * 600, "t_ns": t_gt, **{c: gt[:, i] for i, c in enumerate("xyz")},
         **{k: [v] * 600 for k, v in quat.items()}},
    )  # fmt: skip
    t_p = t0 + np.arange(60, dtype=np.int64) * 100_000_000
    noise = rng.normal(0, NOISE_M, (60, 3))
    noise -= noise.mean(axis=0)  # the fitted translation is then exactly OFFSET
    p = _circle((t_p - t0) / 1e9) - OFFSET + noise
    vo_ok = np.ones(60, bool)
    vo_ok[20:30] = False
    lake.write_partition(
        "poses", log_id,
        {"log_id": [log_id] * 60, "t_ns": t_p, **{c: p[:, i] for i, c in enumerate("xyz")},
         **{k: [v] * 60 for k, v in quat.items()}, "vx": [0.4] * 60, "vy": [0.0] * 60,
         "vz": [0.0] * 60, "sigma_x": [0.1] * 60, "sigma_y": [0.1] * 60, "sigma_z": [0.02] * 60,
         "vo_ok": vo_ok, "solver": ["batch"] * 60, "pipeline_version": ["test"] * 60,
         "kind": ["rate"] * 60},
    )  # fmt: skip
    tracked = vo_ok.copy()
    lake.write_partition(
        "vo", log_id,
        {"log_id": [log_id] * 60, "t_ns": t_p, "tracked": tracked,
         "n_points": np.where(tracked, 120, 0).astype(np.int32), "scale_est": [1.0] * 60,
         **{c: [0.0] * 60 for c in ("dx", "dy", "dz", "dqx", "dqy", "dqz")}, "dqw": [1.0] * 60,
         "n_inliers": np.where(tracked, 80, 0).astype(np.int32)},
    )  # fmt: skip
    rel = {"count": [0, 0, 5, 10, 20, 10, 5, 0, 0, 0],
           "confidence": [None, None, 0.25, 0.35, 0.45, 0.55, 0.65, None, None, None],
           "accuracy": [None, None, 0.2, 0.3, 0.5, 0.6, 0.7, None, None, None]}  # fmt: skip
    metrics = {
        "yaw": {"accuracy": 0.61, "ece": 0.04, "reliability": rel},
        "pitch": {"accuracy": 0.83, "ece": 0.03, "reliability": rel},
        "history": [
            {"epoch": e, "train_loss": 2.0 - 0.3 * e, "val_loss": 2.1 - 0.25 * e,
             "val_acc_yaw": 0.3 + 0.1 * e, "val_acc_pitch": 0.5 + 0.1 * e}
            for e in range(3)
        ],
    }  # fmt: skip
    import datetime as dt

    now = dt.datetime(2025, 1, 1, tzinfo=dt.UTC)
    lake.write_partition(
        "runs", "bc-test",
        {"run_id": ["bc-test"], "kind": ["train-bc"], "config_hash": ["c"], "data_hash": ["d"],
         "seed": [0], "started_at": [now], "finished_at": [now],
         "metrics": [json.dumps(metrics)], "artifact_uri": [str(root)],
         "pipeline_version": ["test"]},
    )  # fmt: skip
    n = 6
    lake.write_partition(
        "closed_loop", "ev1",
        {"eval_id": ["ev1"] * n, "episode": np.arange(n, dtype=np.int32),
         "policy": ["bc"] * 3 + ["direct"] * 3, "mission": ["single"] * n,
         "reached": [True, False, True, True, True, False], "collisions": [0, 1, 0, 0, 0, 2],
         "time_s": [30.0] * n, "path_m": [12.0] * n, "run_id": ["bc-test"] * n, "seed": [0] * n,
         "env": ["calm"] * n, **{c: [0.0] * n for c in ("start_x", "start_y", "start_yaw",
         "goal_x", "goal_y", "coral_visible")}, "waypoints_reached": [1] * n,
         "n_waypoints": [1] * n, "out_of_support": [0] * n, "end_reason": ["done"] * n},
    )  # fmt: skip
    expected = float(np.sqrt(np.mean(np.sum(noise**2, axis=1))))
    return lake_dir, log_id, expected
