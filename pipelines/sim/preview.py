"""A PNG contact sheet of a run: front and down frames beside a top view of the world with
the path (north up)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipelines.sim.logwriter import RunSummary
from pipelines.sim.world import World

__all__ = ["contact_sheet", "write_preview"]


def _label(img: np.ndarray, text: str) -> None:
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)


def contact_sheet(world: World, run: RunSummary, frame_h: int = 240) -> np.ndarray:
    """BGR uint8 sheet: rows of (front, down) frames, and the top view with the path."""
    rows = []
    for i, (front, down) in enumerate(run.previews):
        f = cv2.resize(front, (frame_h * front.shape[1] // front.shape[0], frame_h))
        d = cv2.resize(down, (frame_h * down.shape[1] // down.shape[0], frame_h))
        _label(f, f"front {i}")
        _label(d, f"down {i}")
        rows.append(np.hstack([f, d]))
    side = frame_h * max(len(rows), 2)
    top = cv2.resize(world.top_view(side), (side, side), interpolation=cv2.INTER_AREA)
    scale = side / world.size
    pts = np.stack(
        [run.trajectory[:, 0] * scale, side - 1 - run.trajectory[:, 1] * scale], axis=1
    ).astype(np.int32)
    cv2.polylines(top, [pts.reshape(-1, 1, 2)], False, (0, 255, 255), 2, cv2.LINE_AA)
    if len(pts):
        cv2.circle(top, (int(pts[0, 0]), int(pts[0, 1])), 6, (0, 255, 0), -1)
        cv2.circle(top, (int(pts[-1, 0]), int(pts[-1, 1])), 6, (0, 0, 255), -1)
    _label(
        top,
        f"{world.params.preset} seed {world.seed}: {run.seconds / 60:.1f} min, "
        f"{run.collisions} collisions",
    )
    if not rows:
        return top
    grid = np.vstack(rows)
    if grid.shape[0] < side:
        grid = np.vstack([grid, np.zeros((side - grid.shape[0], grid.shape[1], 3), np.uint8)])
    return np.hstack([grid, top])


def write_preview(path: str | Path, world: World, run: RunSummary) -> Path:
    """Write the contact sheet PNG to ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), contact_sheet(world, run)):
        raise OSError(f"could not write preview PNG {p}")
    return p
