"""World, robot, expert and policy protocol: collisions, coral fraction, presets, goals."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.policy import classes_from_probs, one_hot
from pipelines.sim import (
    PRESETS,
    GoalSequence,
    SimConfig,
    SimEnv,
    UnknownPresetError,
    World,
    WorldMetadataError,
    rotation,
    swim,
)


def test_presets_and_errors() -> None:
    assert set(PRESETS) >= {"calm", "surge", "murky", "sandy"}
    with pytest.raises(UnknownPresetError, match="stormy"):
        World.from_preset("stormy", 1)
    with pytest.raises(WorldMetadataError, match="params_json"):
        World.from_metadata({"nav2goal.world": {"seed": "1"}})


def test_collides_and_coral_fraction(calm_world: World) -> None:
    w = calm_world
    ys, xs = np.nonzero(w.coral_mask)
    x, y = xs[len(xs) // 3] * w.cell, ys[len(ys) // 3] * w.cell
    h = float(w.height(x, y))
    assert w.collides(np.array([x, y, h + 0.05]))
    assert not w.collides(np.array([x, y, h + 3.0]))
    assert w.collides(np.array([-5.0, 10.0, -5.0]))  # outside the map
    R = rotation(0.0, 0.0)
    down = w.coral_fraction(np.array([x, y, h + 1.0]), R, "down")
    assert 0.2 < down <= 1.0
    sand = np.argwhere(~w.coral_mask)
    sx, sy = sand[len(sand) // 2][::-1] * w.cell
    far = w.coral_fraction(np.array([sx, sy, float(w.height(sx, sy)) + 1.0]), R, "down")
    assert far < down


def test_sandy_has_more_sand(calm_world: World) -> None:
    sandy = World.from_preset("sandy", 7)
    assert sandy.coral_mask.mean() < 0.6 * calm_world.coral_mask.mean()


def test_terrain_collisions_are_recorded_and_resolved(
    calm_world: World, blind_config: SimConfig
) -> None:
    env = SimEnv(calm_world, blind_config)
    env.reset(1, start=(60.0, 60.0, 1.0, 0.0))
    for _ in range(60):  # dive for 10 s
        env.step(0, -3)
        p = env.state.position
        assert p[2] >= float(calm_world.height(p[0], p[1])) - 1e-6
    assert env.collisions and env.collisions[0].kind == "terrain"


@pytest.mark.slow
def test_expert_stays_in_world_close_over_reef(calm_world: World, blind_config: SimConfig) -> None:
    run = swim(calm_world, seed=2, seconds=150.0, config=blind_config)
    xy = run.trajectory[:, :2]
    assert calm_world.inside(xy[:, 0], xy[:, 1], 1.0).all()
    assert np.median(run.altitude_m) == pytest.approx(1.0, abs=0.5)
    assert np.percentile(run.altitude_m, 5) > 0.3
    assert run.collisions <= 2
    assert run.coral_under > 0.4


class TurnLeft:
    """A policy that always asks for yaw +3 when the goal is left, -3 when right."""

    def __init__(self) -> None:
        self.goals: list[np.ndarray | None] = []

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        assert image.dtype == np.uint8 and image.shape == (120, 160, 3)
        self.goals.append(goal)
        yaw = 0 if goal is None else int(np.clip(np.sign(goal[1]) * 3, -3, 3))
        return one_hot(yaw), one_hot(0)


def test_policy_drives_towards_goal(calm_world: World) -> None:
    cfg = SimConfig(render_down=False)
    pol = TurnLeft()
    env = SimEnv(calm_world, cfg)
    obs = env.reset(3, start=(60.0, 60.0, 3.0, 0.0))
    goals = GoalSequence(np.array([[60.0, 64.0]]), reach_m=1.0)  # due north: to the left
    for _ in range(12):
        goals.update(obs.state.position[:2], obs.t_ns)
        g = goals.body_goal(obs.state.position[:2], obs.state.yaw)
        yp, pp = pol.predict(obs.front, g)
        yc, pc = classes_from_probs(yp, pp)
        obs = env.step(yc, pc).obs
    assert pol.goals[0] is not None and pol.goals[0][1] == pytest.approx(4.0)
    assert obs.state.yaw > 0.3  # turned left (anticlockwise)


def test_classes_from_probs() -> None:
    p = np.array([0.0, 0.1, 0.0, 0.2, 0.0, 0.7, 0.0])
    assert classes_from_probs(p, one_hot(-3)) == (2, -3)
    rng = np.random.default_rng(0)
    draws = [classes_from_probs(p, p, rng)[0] for _ in range(300)]
    assert set(draws) <= {-2, 0, 2} and 0.6 < np.mean(np.array(draws) == 2) < 0.8
    with pytest.raises(ValueError, match="yaw_probs"):
        classes_from_probs(np.ones(5), p)
    # the rounded mean: 0.1 * -2 + 0.7 * 2 = 1.2 -> 1; a likely climb that never wins the argmax
    climb = np.array([0.0, 0.0, 0.0, 0.45, 0.2, 0.2, 0.15])
    assert classes_from_probs(p, climb, mean=True) == (1, 1)
    assert classes_from_probs(p, climb) == (2, 0)
    assert classes_from_probs(one_hot(-3), one_hot(3), mean=True) == (-3, 3)
    # the climb tail: P(pitch >= 2) = 0.35 reaches 0.3, P(>= 3) = 0.15 does not -> +2; yaw as is
    assert classes_from_probs(p, climb, mean=True, climb_tail=0.3) == (1, 2)
    assert classes_from_probs(p, climb, climb_tail=0.1) == (2, 3)
    assert classes_from_probs(p, climb, mean=True, climb_tail=0.9) == (1, 1)  # no tail that big
    level = np.array([0.0, 0.1, 0.2, 0.4, 0.2, 0.1, 0.0])
    assert classes_from_probs(p, level, mean=True, climb_tail=0.35) == (1, 0)


def test_swim_with_policy_and_goals_logs_policy_source(calm_world: World) -> None:
    pol = TurnLeft()
    cfg = SimConfig(render_down=False, goal_pose="onboard")
    run = swim(calm_world, seed=4, seconds=3.0, policy=pol, goals=[(0.0, 0.0)], config=cfg)
    assert len(pol.goals) == 18 and all(g is not None for g in pol.goals)
    assert run.goals_reached == 0


class Straight:
    """A policy that never turns and holds its depth: it swims into the world's edge."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return one_hot(0), one_hot(0)


@pytest.mark.slow
def test_fence_turns_a_policy_back_before_the_edge(calm_world: World) -> None:
    """Without the fence a straight swimmer is held against the world's edge; with it the
    expert's turn-back rule steers it round inside the margin and hands the yaw back."""
    cam = SimConfig().front.model_copy(update={"width": 16, "height": 12})
    free = SimConfig(render_down=False, front=cam)
    fenced = free.model_copy(update={"fence_margin_m": 12.0})
    runs = {c.fence_margin_m: swim(calm_world, seed=2, seconds=240.0, policy=Straight(), config=c)
            for c in (free, fenced)}  # fmt: skip
    edge = {m: float(np.min(np.r_[r.trajectory[:, :2], calm_world.size - r.trajectory[:, :2]]))
            for m, r in runs.items()}  # fmt: skip
    assert edge[None] == pytest.approx(1.0)  # clamped at the boundary
    assert runs[None].collisions > 50  # one contact every 0.5 s along the edge
    assert edge[12.0] > 9.0  # the turn takes a little room past the margin
    assert runs[12.0].collisions < 5
    assert np.ptp(runs[12.0].trajectory[:, 0]) > 40.0  # it still swims across the world


class Diver:
    """A policy that never turns and always pitches down: it swims into the reef."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return one_hot(0), one_hot(-2)


@pytest.mark.slow
def test_obstacle_shield_keeps_a_diving_policy_off_the_reef(calm_world: World) -> None:
    """Without the shield a diving swimmer is in contact with the reef most of the time; with
    it the expert's avoidance (full climb, turn to the lower side) takes over close to the
    terrain and hands the controls back: no contact, yet the swimmer stays near the bottom."""
    cam = SimConfig().front.model_copy(update={"width": 16, "height": 12})
    free = SimConfig(render_down=False, front=cam, fence_margin_m=12.0)
    shielded = free.model_copy(update={"obstacle_shield": True})
    runs = {c.obstacle_shield: swim(calm_world, seed=2, seconds=120.0, policy=Diver(), config=c)
            for c in (free, shielded)}  # fmt: skip
    assert runs[False].collisions > 100  # one contact every 0.5 s on the seabed
    assert runs[True].collisions == 0
    assert np.median(runs[True].altitude_m) < 2.0  # the policy's dive still drives between
    assert np.ptp(runs[True].trajectory[:, 0]) + np.ptp(runs[True].trajectory[:, 1]) > 20.0


class Climber:
    """A policy that never turns and always pitches up: it climbs away from the reef."""

    def predict(self, image: np.ndarray, goal: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        return one_hot(0), one_hot(2)


@pytest.mark.slow
def test_altitude_ceiling_holds_a_climbing_policy_near_the_reef(calm_world: World) -> None:
    """Without the ceiling a climbing swimmer rises to the surface; with it the expert's
    terrain following dives it back each time it passes the ceiling and hands the pitch
    back, so it stays within a metre or so of the ceiling."""
    cam = SimConfig().front.model_copy(update={"width": 16, "height": 12})
    free = SimConfig(render_down=False, front=cam, fence_margin_m=12.0)
    capped = free.model_copy(update={"altitude_ceiling_m": 4.0})
    runs = {c.altitude_ceiling_m: swim(calm_world, seed=2, seconds=120.0, policy=Climber(),
                                       config=c)
            for c in (free, capped)}  # fmt: skip
    assert np.max(runs[None].altitude_m) > 8.0
    assert np.max(runs[4.0].altitude_m[60:]) < 5.5
    assert np.quantile(runs[4.0].altitude_m[60:], 0.5) > 2.5  # the climber drives below it
    assert runs[4.0].collisions == 0


def test_fence_needs_a_positive_margin() -> None:
    with pytest.raises(ValueError, match="fence_margin_m"):
        SimConfig(fence_margin_m=0.0)
