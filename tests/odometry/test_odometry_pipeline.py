"""End to end on short synthetic logs written to a real lake; VO on real rendered images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipelines.odometry import OdometryConfig, OdometryError, run_odometry
from pipelines.odometry.run import run_odometry_eval
from pipelines.odometry.synthetic import synthetic_log_tables
from storage import Lake


def _lake(tmp: Path, texture: float, drop: tuple[str, ...] = (), seconds: float = 12.0) -> Lake:
    lake = Lake(tmp)
    tabs = synthetic_log_tables("log1", seconds, seed=4, texture=texture)
    with lake.transaction() as tx:
        for name, cols in tabs.items():
            if name in drop:
                continue
            df = pl.DataFrame(cols)
            if name == "frames" and "down" in drop:
                df = df.filter(pl.col("camera") != "down")
            tx.write(name, "log1", df)
    return lake


def _xy_err(lake: Lake) -> np.ndarray:
    """Position error of the rate poses against ground truth at the same stamps, origins
    matched at the first pose (what the evaluation's origin alignment does)."""
    rate = lake.read("poses", "log1").filter(pl.col("kind") == "rate")
    j = rate.join(lake.read("ground_truth", "log1"), on="t_ns", suffix="_gt")
    e = j.select("x", "y", "z").to_numpy() - j.select("x_gt", "y_gt", "z_gt").to_numpy()
    e[:, :2] -= e[0, :2]
    return e


@pytest.mark.slow
def test_run_odometry_writes_vo_and_poses(tmp_path: Path) -> None:
    lake = _lake(tmp_path, 1.0)
    summary = run_odometry(tmp_path)
    r = summary.logs[0]
    assert r.vo_tracked_frac > 0.8 and r.scale_source == "sonar"
    poses = lake.read("poses", "log1")
    front = lake.read("frames", "log1").filter(pl.col("camera") == "front")
    assert poses.filter(pl.col("kind") == "frame")["t_ns"].to_list() == front["t_ns"].to_list()
    rate = poses.filter(pl.col("kind") == "rate")
    assert np.allclose(np.diff(rate["t_ns"].to_numpy()), 1e8)
    gt = lake.read("ground_truth", "log1")
    j = rate.join(gt, on="t_ns", suffix="_gt")
    dz = (j["z"] - j["z_gt"]).to_numpy()
    assert np.sqrt(np.mean(dz**2)) < 0.05
    assert abs(rate["x"][0]) < 1e-6 and abs(rate["y"][0]) < 1e-6
    vo = lake.read("vo", "log1")
    assert (vo.filter(pl.col("tracked"))["scale_est"] > 0).all()
    # evaluation with evo against the log's ground truth: table in lake meta, plot written
    ev = run_odometry_eval(tmp_path, tmp_path / "eval").logs[0]
    meta = lake.read_meta("odometry_eval/log1")["metrics"]
    assert set(meta) == {"poses", "vo_only", "dead_reckoning"}  # the synthetic log has no onboard
    assert Path(ev.plot).stat().st_size > 10_000
    assert meta["poses"]["depth_rmse_m"] < 0.05
    assert meta["poses"]["ape_rmse_m"] < meta["dead_reckoning"]["ape_rmse_m"]
    assert meta["poses"]["ape_rmse_m"] == pytest.approx(
        float(np.sqrt(np.mean(np.sum(_xy_err(lake) ** 2, axis=1)))), rel=0.05
    )
    # stored VO is reused unless forced
    again = run_odometry(tmp_path, config=OdometryConfig(solver="isam2"))
    assert again.logs[0].scale_source == "stored vo table"


@pytest.mark.slow
def test_sand_is_not_tracked_and_no_sonar_warns(tmp_path: Path) -> None:
    _lake(tmp_path, 0.02, drop=("sonar",), seconds=8.0)
    r = run_odometry(tmp_path).logs[0]
    assert r.vo_tracked_frac < 0.2
    assert any("sonar" in w for w in r.warnings)


@pytest.mark.parametrize("missing,word", [("imu", "IMU"), ("down", "downward")])
def test_missing_inputs_are_refused(tmp_path: Path, missing: str, word: str) -> None:
    _lake(tmp_path, 1.0, drop=(missing,), seconds=2.0)
    with pytest.raises(OdometryError, match=word):
        run_odometry(tmp_path, log_id="log1")
