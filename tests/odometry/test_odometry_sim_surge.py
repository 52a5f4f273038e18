"""End to end on a real simulator log: swim a short `surge` run (rendered JPEG frames, every
sensor), ingest the MCAP, run odometry and odometry-eval, check the issue's acceptance figures
that hold on a short log (figures measured in the issue-4 report; thresholds with margin)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.ingest import ingest_log
from pipelines.odometry import run_odometry
from pipelines.odometry.run import run_odometry_eval
from pipelines.sim import World, swim
from storage import Lake

#: seed 2 for 170 s with the default config: ATE 0.57 % of 82 m (onboard 7.16 %, VO-only
#: 3.44 %, dead reckoning 7.15 %), depth RMSE 0.6 cm, scale within 5 % on 99.2 % of 503 tracked
#: keyframes. Short logs are at the mercy of their outages: with the earlier still-water
#: graph, seeds 3 and 11 for 170 s gave 1.32 % and 1.12 %.
SEED = 2
SECONDS = 170.0


@pytest.mark.slow
def test_surge_log_end_to_end_acceptance(tmp_path: Path) -> None:
    log = tmp_path / "surge.mcap"
    swim(World.from_preset("surge", SEED), seed=SEED, seconds=SECONDS, out=log)
    log_id = ingest_log(log, tmp_path / "lake").log_id
    r = run_odometry(tmp_path / "lake").logs[0]
    assert r.scale_source == "sonar" and r.vo_tracked_frac > 0.5
    ev = run_odometry_eval(tmp_path / "lake", tmp_path / "eval").logs[0]
    meta = Lake(tmp_path / "lake").read_meta(f"odometry_eval/{log_id}")
    m = {k: v["ape_rmse_m"] for k, v in meta["metrics"].items()}
    poses = meta["metrics"]["poses"]
    assert set(m) == {"poses", "onboard_odom", "vo_only", "dead_reckoning"}
    assert poses["distance_m"] > 0.8 * 0.41 * SECONDS  # it swam; the ATE is relative to this
    assert poses["ape_pct_distance"] <= 1.0
    assert 3 * m["poses"] <= m["onboard_odom"]
    assert m["poses"] < m["vo_only"] and m["poses"] < m["dead_reckoning"]
    assert poses["depth_rmse_m"] <= 0.05
    sc = meta["scale_accuracy"]
    assert sc["n_tracked"] == int(sc["n_tracked"]) > 100
    assert sc["within_5pct_all"] >= WITHIN_5PCT_MIN
    # the smoothed poses' own scale (VO units over their displacement) at least as good
    ps = meta["scale_accuracy_poses"]
    assert ps["source"] == "poses" and ps["n_tracked"] == sc["n_tracked"]
    assert ps["within_5pct_all"] >= WITHIN_5PCT_MIN
    assert Path(ev.plot).stat().st_size > 10_000


#: the default ScaleConfig (H = 10 mean after rejecting inconsistent estimates): 0.992 measured
#: on this log (shorth of 10 without rejection: 0.938; per-pair: 0.865)
WITHIN_5PCT_MIN = 0.95
