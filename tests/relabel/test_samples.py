"""The time join of frames, actions, labels and poses, segments and the sigma gate."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipelines.relabel import JoinConfig, LabelFileError
from pipelines.relabel.labels import validate_labels
from pipelines.relabel.samples import build_samples, segment_breaks, yaw_from_quaternion
from storage import Lake
from tests.relabel.conftest import PERIOD_NS, SynthLog

_POSE = ("t_ns", "x", "y", "z", "qw", "qx", "qy", "qz", "sigma_x", "sigma_y")


def _inputs(lake: Lake, log_id: str) -> tuple[pl.DataFrame, pl.DataFrame, pl.DataFrame]:
    fr = lake.scan("frames", log_id).filter(pl.col("camera") == "front").select("t_ns", "frame_idx")
    act = lake.scan("actions", log_id).select("t_ns", "yaw_class", "pitch_class", "source")
    ps = lake.scan("poses", log_id).filter(pl.col("kind") == "frame").select(_POSE)
    return fr.collect(), act.collect(), ps.collect()


@settings(max_examples=60)
@given(st.floats(-np.pi, np.pi), st.floats(-1.4, 1.4), st.floats(-np.pi, np.pi), st.floats(0.2, 5))
def test_yaw_is_heading_of_body_x_about_world_z(
    yaw: float, pitch: float, roll: float, s: float
) -> None:
    r = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    qx, qy, qz, qw = r.as_quat() * s  # any norm
    fwd = r.apply([1.0, 0.0, 0.0])
    got = yaw_from_quaternion(np.array([qw]), np.array([qx]), np.array([qy]), np.array([qz]))[0]
    assert -np.pi < got <= np.pi
    assert abs(np.angle(np.exp(1j * (got - np.arctan2(fwd[1], fwd[0]))))) < 1e-9


def test_segment_breaks_on_gaps_in_any_stream() -> None:
    t = np.arange(10, dtype=np.int64) * 10
    assert segment_breaks(t, [t], 15).tolist() == [True] + [False] * 9
    tf = np.delete(t, [4, 5])  # frames 4, 5 missing: samples 3 -> 6 are 30 apart
    assert np.flatnonzero(segment_breaks(tf, [tf], 15)).tolist() == [0, 4]
    ta = np.delete(t, [7, 8]) + 3  # an action gap (63, 93), lagging the frames: one cut at 75
    assert np.flatnonzero(segment_breaks(t, [t, ta], 15)).tolist() == [0, 8]
    assert np.flatnonzero(segment_breaks(t, [t, ta], 40)).tolist() == [0]


def test_samples_join_and_segments(
    lake_factory: Callable[..., tuple[Lake, list[SynthLog]]],
) -> None:
    lake, (log,) = lake_factory(
        n_logs=1, n=200, frame_gaps=((40, 45),), action_gaps=((100, 104),), pose_gaps=((150, 151),)
    )
    fr, act, ps = _inputs(lake, log.log_id)
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig())
    # 5 frames missing; 4 actions missing (20 ms lag, 100 ms tolerance: those frames drop);
    # one pose missing (that frame drops)
    assert rep.n_frames == 195 and rep.dropped_no_action == 4 and rep.dropped_no_pose == 1
    assert s.height == 190 == rep.n_samples
    # segments: frame gap (0.83 s), action gap (0.83 s) end segments; a 0.33 s pose gap does not
    starts = s.filter(pl.col("step") == 0)["t_ns"].to_list()
    assert starts == [log.t_ns[0], log.t_ns[45], log.t_ns[104]]
    assert s["segment_id"].to_list() == sorted(s["segment_id"].to_list())
    assert (
        s.group_by("segment_id").agg((pl.col("step").max() + 1 == pl.len()).alias("ok"))["ok"]
    ).all()
    # actions and poses are the right ones
    i = np.searchsorted(log.t_ns, s["t_ns"].to_numpy())
    np.testing.assert_array_equal(s["yaw_class"].to_numpy(), log.yaw_class[i])
    np.testing.assert_allclose(s["x"].to_numpy(), log.x[i])
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (s["yaw"].to_numpy() - log.yaw[i]))), 0, atol=1e-9
    )
    assert set(s["label_source"].unique().to_list()) == {"action"}
    assert s["t_ns"].is_sorted()
    # a longer limit joins the segments the gaps cut
    s2, rep2 = build_samples(log.log_id, fr, act, ps, JoinConfig(max_gap_ns=2 * 10**9))
    assert rep2.n_segments == 1 and s2["step"].to_list() == list(range(s2.height))


def test_tolerances_drop_frames_without_a_close_action(
    lake_factory: Callable[..., tuple[Lake, list[SynthLog]]],
) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=30, action_lag_ns=60_000_000)
    fr, act, ps = _inputs(lake, log.log_id)
    s, _ = build_samples(log.log_id, fr, act, ps, JoinConfig())
    assert s.height == 30
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig(action_tolerance_ns=50_000_000))
    assert s.height == 0 and rep.dropped_no_action == 30
    # 'backward' takes the last action at or before the frame: with a 60 ms lag, the previous one
    s, _ = build_samples(
        log.log_id,
        fr,
        act,
        ps,
        JoinConfig(action_strategy="backward", action_tolerance_ns=PERIOD_NS),
    )
    np.testing.assert_array_equal(s["yaw_class"].to_numpy(), log.yaw_class[:-1])


def test_labels_override_actions_and_fill_frames_without_actions(
    lake_factory: Callable[..., tuple[Lake, list[SynthLog]]],
) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=60, action_gaps=((20, 60),))
    fr, act, ps = _inputs(lake, log.log_id)
    # by frame index: frames 10..49 (half of them in the action gap), yaw 3 / pitch -3
    lab = validate_labels(
        pl.DataFrame(
            {
                "log_id": log.log_id,
                "frame_idx": list(range(10, 50)) + [999],
                "yaw_class": 3,
                "pitch_class": -3,
            }
        )
    )
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig(), lab)
    assert s.height == 50 and rep.n_labelled == 40 and rep.labels_unmatched == 1
    lab_rows = s.filter(pl.col("label_source") == "label")
    assert lab_rows["frame_idx"].to_list() == list(range(10, 50))
    assert set(lab_rows["yaw_class"].to_list()) == {3} and set(
        lab_rows["pitch_class"].to_list()
    ) == {-3}
    act_rows = s.filter(pl.col("label_source") == "action")
    np.testing.assert_array_equal(act_rows["yaw_class"].to_numpy(), log.yaw_class[:10])
    assert rep.n_segments == 1  # labels make the action stream continuous
    # by time: nearest within the label tolerance
    lab_t = validate_labels(
        pl.DataFrame(
            {
                "log_id": log.log_id,
                "t_ns": log.t_ns[[3, 30]] + 500_000,
                "yaw_class": -2,
                "pitch_class": 1,
            }
        )
    )
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig(), lab_t)
    assert s.filter(pl.col("label_source") == "label")["frame_idx"].to_list() == [3, 30]
    assert s.filter(pl.col("frame_idx") == 30)["yaw_class"].item() == -2


def test_labels_of_one_head_keep_the_other_as_logged(
    lake_factory: Callable[..., tuple[Lake, list[SynthLog]]],
) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=60, action_gaps=((20, 60),))
    fr, act, ps = _inputs(lake, log.log_id)
    lab = validate_labels(
        pl.DataFrame(
            {"log_id": log.log_id, "frame_idx": range(10, 50), "yaw_class": 3, "pitch_class": -3}
        )
    )
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig(label_heads=("pitch",)), lab)
    # a label where no action was logged makes no sample: its yaw would be nobody's
    assert s["frame_idx"].to_list() == list(range(20))
    np.testing.assert_array_equal(s["yaw_class"].to_numpy(), log.yaw_class[:20])
    np.testing.assert_array_equal(s["pitch_class"].to_numpy()[:10], log.pitch_class[:10])
    assert set(s["pitch_class"].to_list()[10:]) == {-3}
    assert s["label_source"].to_list() == ["action"] * 10 + ["label"] * 10
    assert rep.n_labelled == 10 and rep.dropped_no_action == 40
    s, _ = build_samples(log.log_id, fr, act, ps, JoinConfig(label_heads=("yaw",)), lab)
    assert set(s["yaw_class"].to_list()[10:]) == {3}
    np.testing.assert_array_equal(s["pitch_class"].to_numpy(), log.pitch_class[:20])
    with pytest.raises(ValueError, match="named twice"):
        JoinConfig(label_heads=("pitch", "pitch"))


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (
            {"log_id": ["a"], "frame_idx": [1], "yaw_class": [4], "pitch_class": [0]},
            "yaw_class = 4",
        ),
        ({"log_id": ["a"], "yaw_class": [1], "pitch_class": [0]}, "t_ns"),
        ({"log_id": ["a"], "frame_idx": [1]}, "missing column"),
        (
            {"log_id": ["a", "a"], "frame_idx": [1, 1], "yaw_class": [0, 1], "pitch_class": [0, 0]},
            "more than once",
        ),
        ({"log_id": ["a"], "t_ns": [None], "yaw_class": [0], "pitch_class": [0]}, "empty"),
    ],
)
def test_bad_label_files_are_named(bad: dict[str, list[object]], match: str) -> None:
    with pytest.raises(LabelFileError, match=match):
        validate_labels(pl.DataFrame(bad))


def test_sigma_gate(lake_factory: Callable[..., tuple[Lake, list[SynthLog]]]) -> None:
    sigma = np.where((np.arange(80) >= 30) & (np.arange(80) < 40), 3.0, 0.2)
    lake, (log,) = lake_factory(n_logs=1, n=80, sigma=sigma)
    fr, act, ps = _inputs(lake, log.log_id)
    s, rep = build_samples(log.log_id, fr, act, ps, JoinConfig(max_sigma_xy_m=1.0))
    np.testing.assert_allclose(s["sigma_xy"].to_numpy(), sigma, rtol=1e-9)
    assert s.filter(~pl.col("quality_ok"))["frame_idx"].to_list() == list(range(30, 40))
    assert rep.n_quality_ok == 70 and rep.n_segments == 1
    s, _ = build_samples(log.log_id, fr, act, ps, JoinConfig(max_sigma_xy_m=5.0))
    assert s["quality_ok"].all()


def test_collision_cut_drops_the_frames_around_each_collision_and_splits_the_segment(
    lake_factory: Callable[..., tuple[Lake, list[SynthLog]]],
) -> None:
    lake, (log,) = lake_factory(n_logs=1, n=200)
    fr, act, ps = _inputs(lake, log.log_id)
    coll = np.array([log.t_ns[100], log.t_ns[195]], dtype=np.int64)
    whole, rep0 = build_samples(log.log_id, fr, act, ps, JoinConfig(), None, coll)
    assert rep0.dropped_collision == 0 and rep0.n_segments == 1  # (0, 0): collisions ignored
    cfg = JoinConfig(collision_cut_s=(2.05, 1.05))
    s, rep = build_samples(log.log_id, fr, act, ps, cfg, None, coll)
    t = s["t_ns"].to_numpy()
    for tc in coll:
        assert not np.any((t >= tc - 2_050_000_000) & (t <= tc + 1_050_000_000))
    # 2.05 s before and 1.05 s after at 6 Hz: 12 + 1 + 6 frames around the first, 12 + 1 +
    # the 4 left of the log around the second
    assert rep.dropped_collision == 19 + 17 == whole.height - s.height
    starts = s.filter(pl.col("step") == 0)["t_ns"].to_list()
    assert starts == [log.t_ns[0], log.t_ns[107]] and rep.n_segments == 2
    assert (
        s.group_by("segment_id").agg((pl.col("step").max() + 1 == pl.len()).alias("ok"))["ok"]
    ).all()
    # the kept rows are the uncut rows, unchanged
    kept = whole.filter(pl.col("t_ns").is_in(list(t))).drop("segment_id", "step")
    assert kept.equals(s.drop("segment_id", "step"))
    with pytest.raises(ValueError, match="non-negative"):
        JoinConfig(collision_cut_s=(-1.0, 0.0))
