"""tools/sonar_error_sources.py on a real simulator log: its four factors must multiply to the
stage's own raw sonar estimate over the true scale (so the tool measures the estimator the stage
runs, from the same points and readings), and each factor must have the sign its geometry
gives it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from pipelines.ingest import ingest_log
from pipelines.sim import World, swim
from storage import Lake

TOOL = Path(__file__).resolve().parents[2] / "tools" / "sonar_error_sources.py"


@pytest.mark.slow
def test_factors_multiply_to_the_raw_estimates_error(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("sonar_error_sources", TOOL)
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    log = tmp_path / "surge.mcap"
    swim(World.from_preset("surge", 5), seed=5, seconds=40.0, out=log)
    log_id = ingest_log(log, tmp_path / "lake").log_id
    d = tool.factors(Lake(tmp_path / "lake"), log_id)
    f, raw, truth = d["f"], d["raw"], d["truth"]
    has = np.all(np.isfinite(f), axis=1)
    assert has.sum() > 50  # tracked keyframes with an estimate
    np.testing.assert_allclose(f[has].sum(axis=1), np.log(raw[has] / truth[has]), atol=1e-9)
    assert np.all(f[has, 1] > -0.01)  # cover: no VO point nearer than the terrain's nearest
    assert np.all(f[has, 2] < 1e-3)  # sampling: 49 rays never find nearer than the dense cone
    assert np.median(np.abs(f[has, 0])) < 0.03  # the points lie on the terrain
    counts = tool.report(log_id, d)
    assert set(counts) == {"vo", "cover", "sampling", "noise", "none alone"}
