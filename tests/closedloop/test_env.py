"""The Reef environment: gymnasium API, waypoints, endings, coral visible, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from pipelines.closedloop import REEF_ID
from pipelines.closedloop.config import EpisodeConfig
from pipelines.closedloop.episode import run_episode
from pipelines.closedloop.errors import PolicyError
from pipelines.closedloop.missions import Mission
from pipelines.closedloop.policies import DirectPolicy, direct_yaw_class
from pipelines.closedloop.reef import ReefEnv
from tests.closedloop.conftest import SMALL, WORLD


def test_registered_env_passes_gymnasium_checks() -> None:
    env = gym.make(
        REEF_ID, preset=WORLD["preset"], world_seed=WORLD["seed"],
        world_overrides=WORLD["overrides"], sim_config=SMALL,
        goal=(60.0, 60.0), start=(50.0, 50.0, 0.0),
    )  # fmt: skip
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (36, 48, 3) and obs["image"].dtype == np.uint8
    assert env.action_space == gym.spaces.MultiDiscrete([7, 7])
    # the goal is in the body frame: heading east from (50, 50), (60, 60) is ahead-left
    np.testing.assert_allclose(obs["goal"], [10.0, 10.0], atol=1e-5)
    assert 0.0 <= info["coral_visible"] <= 1.0


def test_direct_reaches_every_waypoint_in_order(reef: ReefEnv) -> None:
    wps = np.array([[48.0, 41.0], [51.0, 44.0], [52.0, 48.0]])
    m = Mission("m", "waypoints", (44.0, 40.0), 0.0, wps)
    r = run_episode(reef, DirectPolicy(), m, seed=0)
    assert r.end_reason == "reached" and r.waypoints_reached == 3 and r.reached
    wp = np.array(r.trace["wp"])
    assert (np.diff(wp) >= 0).all() and wp[-1] == 3
    xy = np.column_stack([r.trace["x"], r.trace["y"]])
    for k, w in enumerate(wps):  # waypoint k counted when the robot came within reach of it
        first = int(np.argmax(wp > k))
        assert np.hypot(*(xy[first] - w)) <= reef.config.reach_m + 1e-9
    assert r.path_m == pytest.approx(0.41 * r.time_s, rel=0.02)  # constant thrust, level
    assert r.coral_visible == pytest.approx(np.nansum(r.trace["coral"][1:]))
    assert 0 < r.coral_visible < len(r.trace["coral"])  # fractions in [0, 1] per step


def test_collision_ends_the_episode(world: object) -> None:
    env = ReefEnv(world=world, sim_config=SMALL, config=EpisodeConfig(start_altitude_m=0.3))
    heads = env.backend.world.heads
    i = int(np.argmax(heads.height))
    hx, hy = heads.xy[i]
    # start low, 6 m west of the tallest coral head, heading straight at it, goal beyond it
    start_z = float(env.backend.world.height(np.array([hx - 6.0]), np.array([hy]))[0]) + 0.4
    m = Mission("c", "pair", (hx - 6.0, hy), 0.0, np.array([[hx + 8.0, hy]]), start_z=start_z)
    r = run_episode(env, DirectPolicy(), m, seed=0)
    assert r.end_reason == "collision" and r.collisions == 1 and not r.reached


def test_time_limit_and_leaving_the_world(world: object) -> None:
    cfg = EpisodeConfig(time_slack=1.0, time_margin_s=3.0, coral_stride=12)
    reef = ReefEnv(world=world, sim_config=SMALL, config=cfg, render_images=False)

    class Circle:
        def predict(
            self, image: np.ndarray, goal: np.ndarray | None
        ) -> tuple[np.ndarray, np.ndarray]:
            p = np.zeros(7)
            p[6] = 1.0
            q = np.zeros(7)
            q[3] = 1.0
            return p, q

    far = Mission("t", "pair", (60.0, 60.0), 0.0, np.array([[64.0, 60.0]]))
    r = run_episode(reef, Circle(), far, seed=0)
    assert r.end_reason == "time_limit"
    assert r.time_s == pytest.approx(1.0 * 4.0 / 0.41 + 3.0, abs=1 / 6 + 1e-6)
    out = Mission("o", "pair", (2.5, 60.0), np.pi, np.array([[-30.0, 60.0]]))
    assert run_episode(reef, DirectPolicy(), out, seed=0).end_reason == "left_world"


def test_direct_yaw_is_proportional_and_saturates() -> None:
    g = 3.0 / np.deg2rad(45.0)
    assert direct_yaw_class(np.array([5.0, 0.0]), g) == 0
    assert direct_yaw_class(np.array([5.0, 5.0]), g) == 3  # 45 deg left: full left
    assert direct_yaw_class(np.array([5.0, -5.0]), g) == -3
    assert direct_yaw_class(np.array([10.0, 10.0 * np.tan(np.deg2rad(15))]), g) == 1
    assert direct_yaw_class(None, g) == 0
    yaw, pitch = DirectPolicy().predict(np.zeros((4, 4, 3), np.uint8), np.array([0.0, 3.0]))
    assert yaw.argmax() - 3 == 3 and pitch.argmax() - 3 == 0


def test_reef_runs_the_simulators_step_api(world: object) -> None:
    """Reef's image is the simulator's logged front frame (noise, JPEG) and its motion the
    simulator's (with its water current)."""
    import cv2

    from pipelines.sim.world import World

    env = ReefEnv(world=world, sim_config=SMALL, config=EpisodeConfig(coral_stride=12))
    m = Mission("s", "pair", (50.0, 50.0), 0.3, np.array([[70.0, 50.0]]))
    obs, _ = env.reset(seed=5, options={"mission": m})
    for _ in range(3):
        obs, *_ = env.step(np.array([4, 3]))
    jpeg = env.backend.sim._obs.front_jpeg  # type: ignore[attr-defined]
    logged = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(obs["image"], logged)
    assert len(np.unique(obs["image"])) > 10  # a real rendered frame, not a blank
    # a steady 0.3 m/s current: the ground track differs from still water's 0.41 m/s
    drift = World(world.params.model_copy(update={"current_mean_mps": 0.3}), world.seed)  # type: ignore[attr-defined]
    still = ReefEnv(world=world, sim_config=SMALL, render_images=False)
    moving = ReefEnv(world=drift, sim_config=SMALL, render_images=False)
    ends = []
    for e in (still, moving):
        e.reset(seed=5, options={"mission": m})
        for _ in range(30):
            _, _, term, trunc, info = e.step(np.array([3, 3]))
        ends.append(np.array(info["pose"][:2]))
    assert np.hypot(*(ends[0] - (50.0, 50.0))) == pytest.approx(0.41 * 5.0, rel=1e-3)
    assert np.hypot(*(ends[1] - ends[0])) == pytest.approx(0.3 * 5.0, rel=1e-2)


def test_goal_clip_keeps_direction_and_caps_range() -> None:
    from pipelines.closedloop.policies import GoalClipPolicy

    seen: list[np.ndarray] = []

    class Spy:
        def predict(
            self, image: np.ndarray, goal: np.ndarray | None
        ) -> tuple[np.ndarray, np.ndarray]:
            seen.append(np.asarray(goal))
            return DirectPolicy().predict(image, goal)

    p = GoalClipPolicy(Spy(), 2.0)
    p.predict(np.zeros((4, 4, 3), np.uint8), np.array([30.0, -40.0]))
    p.predict(np.zeros((4, 4, 3), np.uint8), np.array([1.0, 1.0]))
    np.testing.assert_allclose(seen[0], [1.2, -1.6])  # 50 m at (0.6, -0.8) -> 2 m
    np.testing.assert_allclose(seen[1], [1.0, 1.0])  # within range: unchanged
    floor = GoalClipPolicy(Spy(), None, 4.0)  # a floor alone: far goals as they are
    for g in ([30.0, -40.0], [0.0, 2.0], [0.0, 0.0]):
        floor.predict(np.zeros((4, 4, 3), np.uint8), np.array(g))
    np.testing.assert_allclose(seen[2:], [[30.0, -40.0], [0.0, 4.0], [0.0, 0.0]])
    GoalClipPolicy(Spy(), 3.0, 3.0)  # clip and floor may meet: the goal always at 3 m
    for args, match in (((0.0, None), "clip range must be positive"),
                        ((None, -1.0), "floor range must be positive"),
                        ((3.0, 4.0), "beyond the clip")):  # fmt: skip
        with pytest.raises(PolicyError, match=match):
            GoalClipPolicy(Spy(), *args)


def test_ensemble_averages_its_members_and_resets_them() -> None:
    """The ensemble's distributions are the members' mean (still distributions), computed from
    the same image and goal; reset reaches every member."""
    from pipelines.closedloop.errors import PolicyError
    from pipelines.closedloop.policies import EnsemblePolicy
    from tests.closedloop.conftest import BrightSidePolicy

    resets: list[int] = []

    class Counting(DirectPolicy):
        def reset(self) -> None:
            resets.append(1)

    img = np.zeros((36, 48, 3), np.uint8)
    img[:, :24] = 200  # bright left half: BrightSidePolicy turns one class further left
    goal = np.array([3.0, 0.5])
    a, b = BrightSidePolicy(), Counting()
    yaw, pitch = EnsemblePolicy([a, b]).predict(img, goal)
    (ya, pa), (yb, pb) = a.predict(img, goal), b.predict(img, goal)
    np.testing.assert_allclose(yaw, (ya + yb) / 2)
    np.testing.assert_allclose(pitch, (pa + pb) / 2)
    assert np.isclose(yaw.sum(), 1.0) and np.argmax(ya) != np.argmax(yb)
    e = EnsemblePolicy([b, Counting()])
    e.reset()
    assert len(resets) == 2
    with pytest.raises(PolicyError, match="at least one"):
        EnsemblePolicy([])
