"""The report: statistics with known answers, every section from its data, and a headless
Chromium that renders the page with every image loaded."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipelines.report import ate_translation, build_report, false_stretches, sensor_stats
from storage import Lake

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def test_sensor_stats_rate_and_gaps() -> None:
    t = np.arange(0, 1000, dtype=np.int64) * 10_000_000  # 100 Hz for 10 s
    t = np.delete(t, np.arange(300, 350))  # a 0.5 s gap
    s = sensor_stats("imu", t)
    assert s.rate_hz == pytest.approx(100.0)
    assert s.n_gaps == 1 and s.gaps[0] == (299 * 10_000_000, 350 * 10_000_000)
    assert s.max_gap_s == pytest.approx(0.51)
    assert sensor_stats("empty", np.array([], dtype=np.int64)).n == 0


@given(st.lists(st.booleans(), max_size=60))
def test_false_stretches_cover_exactly_the_false_runs(ok: list[bool]) -> None:
    t = np.arange(len(ok), dtype=np.int64) * 7
    runs = false_stretches(t, np.array(ok, dtype=bool))
    covered = np.zeros(len(ok), bool)
    for a, b in runs:
        assert a <= b
        covered[a // 7 : b // 7 + 1] = True
    assert (covered == ~np.array(ok, dtype=bool)).all()
    # stretches are separated by at least one ok sample
    assert all(b1 + 7 < a2 for (_, b1), (a2, _) in zip(runs, runs[1:], strict=False))


@given(st.floats(-50, 50), st.floats(-50, 50), st.floats(-5, 5))
def test_ate_is_invariant_to_a_translation(dx: float, dy: float, dz: float) -> None:
    rng = np.random.default_rng(1)
    tg = np.arange(200, dtype=np.int64) * 10_000_000
    g = np.cumsum(rng.normal(0, 0.05, (200, 3)), axis=0)
    te = tg[::5]
    e = g[::5] + rng.normal(0, 0.02, (40, 3))
    a = ate_translation(te, e, tg, g)
    b = ate_translation(te, e + [dx, dy, dz], tg, g)
    assert a is not None and b is not None
    assert b.rmse_m == pytest.approx(a.rmse_m, abs=1e-9)
    assert ate_translation(te + 10**12, e, tg, g) is None  # no overlap in time


def test_report_has_every_section_from_its_data(report_lake, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    lake, log_id, expected_ate = report_lake
    s = build_report(lake, tmp_path / "out")
    assert s.n_logs == 1 and s.n_runs == 1
    assert s.sections == ("Overview", f"Log {log_id}", "Runs", "Run bc-test", "Closed loop")
    page = s.path.read_text()
    imgs = re.findall(r'<img src="([^"]+)"', page)
    assert len(imgs) == s.n_images == 7  # sensors, VO, trajectory, accuracy, curves, calib, CL
    for rel in imgs:
        assert (s.path.parent / rel).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ate = float(re.search(r"RMSE ([0-9.]+) m", page).group(1))  # type: ignore[union-attr]
    assert ate == pytest.approx(expected_ate, abs=1e-3)
    assert "1 outage stretch(es), longest 0.90 s" in page
    # an empty lake still gives a page, with only the overview
    empty = build_report(tmp_path / "nolake", tmp_path / "out2")
    assert empty.sections == ("Overview",) and "no logs yet" in empty.path.read_text()
    assert Lake(lake).has("closed_loop")


_PROBE = """<script>
function check(){var im=document.images;var ok=im.length>0;
for(var i=0;i<im.length;i++){if(!(im[i].complete&&im[i].naturalWidth>0)){ok=false;}}
if(ok){document.title='ALL-IMAGES-LOADED '+im.length;}else{setTimeout(check,50);}}
window.addEventListener('load',check);</script></body>"""


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_report_renders_in_headless_chromium(report_lake, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    lake, _, _ = report_lake
    s = build_report(lake, tmp_path / "out")
    probe = s.path.with_name("probe.html")
    probe.write_text(s.path.read_text().replace("</body>", _PROBE))
    cmd = [
        str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", f"--user-data-dir={tmp_path / 'chromium'}",
        "--virtual-time-budget=10000", "--dump-dom", probe.as_uri(),
    ]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    title = re.search(r"<title>([^<]*)</title>", out.stdout)
    assert title is not None and title.group(1) == f"ALL-IMAGES-LOADED {s.n_images}", out.stdout[
        :500
    ]
