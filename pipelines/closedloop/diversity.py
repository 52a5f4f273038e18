"""How diverse a data set is: the spread of headings (``samples.yaw``) and of goal directions
(``goals.g_bearing``) in the relabelled tables, and of the actions taken. Pure numpy."""

from __future__ import annotations

import numpy as np

__all__ = ["circular_spread", "histogram_entropy", "summarise_diversity"]


def circular_spread(angles_rad: np.ndarray) -> float:
    """``1 - R``, R the mean resultant length: 0 when all angles agree, 1 for a uniform
    spread."""
    a = np.asarray(angles_rad, dtype=np.float64)
    if a.size == 0:
        return float("nan")
    return float(1.0 - np.hypot(np.cos(a).mean(), np.sin(a).mean()))


def histogram_entropy(angles_rad: np.ndarray, bins: int = 16) -> float:
    """Entropy (nats) of the angles' histogram over ``bins`` equal sectors of (-pi, pi];
    ``ln(bins)`` for a uniform spread."""
    a = np.asarray(angles_rad, dtype=np.float64)
    if a.size == 0:
        return float("nan")
    h, _ = np.histogram(np.mod(a + np.pi, 2 * np.pi), bins=bins, range=(0.0, 2 * np.pi))
    p = h[h > 0] / h.sum()
    return float(-(p * np.log(p)).sum())


def summarise_diversity(
    yaw: np.ndarray,
    g_bearing: np.ndarray,
    yaw_class: np.ndarray,
    turn_rate: np.ndarray,
    horizon_bearing: np.ndarray | None = None,
) -> dict[str, float]:
    """Heading and goal-direction spreads (of the ``goals`` table, and of the bearing to the
    pose a fixed horizon ahead), action entropy and mean |turn rate| (rad/s)."""
    hb = np.asarray(horizon_bearing if horizon_bearing is not None else [], dtype=np.float64)
    yc = np.asarray(yaw_class, dtype=np.int64)
    cnt = np.bincount(yc + 3, minlength=7) if yc.size else np.zeros(7)
    p = cnt[cnt > 0] / max(cnt.sum(), 1)
    return {
        "n_samples": float(np.asarray(yaw).size),
        "n_goals": float(np.asarray(g_bearing).size),
        "heading_spread": circular_spread(yaw),
        "heading_entropy_nats": histogram_entropy(yaw),
        "goal_bearing_spread": circular_spread(g_bearing),
        "goal_bearing_entropy_nats": histogram_entropy(g_bearing),
        "goal_bearing_std_rad": float(np.std(g_bearing))
        if np.asarray(g_bearing).size
        else float("nan"),
        "horizon_bearing_spread": circular_spread(hb),
        "horizon_bearing_std_rad": float(np.std(hb)) if hb.size else float("nan"),
        "yaw_class_entropy_nats": float(-(p * np.log(p)).sum()) if p.size else float("nan"),
        "mean_abs_turn_rate": float(np.mean(np.abs(turn_rate)))
        if np.asarray(turn_rate).size
        else float("nan"),
    }
