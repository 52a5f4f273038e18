"""End to end on short synthetic logs written to a real lake; VO on real rendered images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from pipelines.cli import app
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
    assert r.n_solves >= 2  # the graph again after the sonar scale's second pass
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
    lost = vo.filter(~pl.col("tracked")).select("dx", "dy", "dz", "dqw", "dqx", "dqy", "dqz")
    assert lost.height >= 1 and lost.null_count().sum_horizontal().item() == 7 * lost.height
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


@pytest.mark.slow
def test_the_bundle_refinement_from_the_command(tmp_path: Path) -> None:
    """`nav2goal odometry --bundle-window 5` recomputes the stored VO with each pair re-solved
    in its window: the same keyframes, directions within a few degrees of the two-view ones,
    poses as near the truth; a window the config refuses is a clear error."""
    lake = _lake(tmp_path, 1.0)
    runner = CliRunner()
    r = runner.invoke(app, ["odometry", "--lake", str(tmp_path)])
    assert r.exit_code == 0, r.output
    plain, err0 = lake.read("vo", "log1"), _xy_err(lake)
    r = runner.invoke(app, ["odometry", "--lake", str(tmp_path), "--bundle-window", "5"])
    assert r.exit_code == 0, r.output
    assert "scale from sonar" in " ".join(r.output.split())  # recomputed, not the stored table
    ref, err1 = lake.read("vo", "log1"), _xy_err(lake)
    assert ref["t_ns"].to_list() == plain["t_ns"].to_list()
    both = (plain["tracked"] & ref["tracked"]).to_numpy()
    assert both.sum() > 0.8 * len(both)
    d0 = plain.select("dx", "dy", "dz").to_numpy()[both]
    d1 = ref.select("dx", "dy", "dz").to_numpy()[both]
    assert not np.allclose(d0, d1)
    cos = np.sum(d0 * d1, axis=1) / np.linalg.norm(d0, axis=1) / np.linalg.norm(d1, axis=1)
    assert np.median(np.degrees(np.arccos(np.clip(cos, -1, 1)))) < 3.0
    rms = [float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))) for e in (err0, err1)]
    assert rms[1] < 1.5 * rms[0] + 0.05, rms
    r = runner.invoke(app, ["odometry", "--lake", str(tmp_path), "--bundle-window", "-1"])
    assert r.exit_code == 1 and "bundle_window" in r.output
