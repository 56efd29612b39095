"""Label sizes that read on a projector, and a layout where labels never overlap.

viser draws a screen-space label at ``12 px * font_screen_scale`` per em. On a 1920 x 1080
projector a fixed scale gave 9 px text; :func:`font_scale` grows it with the viewport
(at least 14 px capitals at 1080 px high, more in presentation mode).

:func:`declutter` places labels in screen space for a camera: each label is a box of its
text's size beside its point; in order of importance (traps, saddles, nodes, the rest)
each takes the first of four anchors (above, below, right, left of its point) whose box
overlaps no box already placed; a label with no free anchor is hidden (its marker stays,
and the panel lists every point).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ANCHORS", "CameraView", "Placement", "declutter", "font_scale", "label_box"]

EM_PX = 12.0
"""viser's screen-label em at font_screen_scale 1, CSS px."""
CAP_HEIGHT_EM = 0.72
"""Height of capital letters, in em (system sans-serif)."""
MIN_CAP_PX = 14.0
"""Capitals at least this high on a 1080-pixel-high view."""
CHAR_EM = 0.56
"""Average advance of a character, in em."""

ANCHORS = ("bottom-center", "top-center", "center-left", "center-right")
"""Tried in order: above the point, below it, right of it, left of it."""


def font_scale(view_height_px: float, presentation: bool = False) -> float:
    """viser's ``font_screen_scale`` for a view this many CSS pixels high: capitals of
    :data:`MIN_CAP_PX` at 1080 px, in proportion to the height, never below 1; 1.5 times
    that in presentation mode.

    >>> round(font_scale(1080) * EM_PX * CAP_HEIGHT_EM, 1), font_scale(400)
    (14.0, 1.0)
    """
    cap_px = MIN_CAP_PX * max(view_height_px, 1.0) / 1080.0
    scale = max(1.0, cap_px / (EM_PX * CAP_HEIGHT_EM))
    return scale * (1.5 if presentation else 1.0)


@dataclass(frozen=True)
class CameraView:
    """A pinhole camera as a client reports it (viser's CameraHandle), world units."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float]
    fov_rad: float
    """Vertical field of view."""
    width_px: float
    height_px: float

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Screen pixels (N, 2) of world points (N, 3), y down, and which lie in front."""
        pos = np.asarray(self.position, dtype=float)
        fwd = np.asarray(self.look_at, dtype=float) - pos
        fwd /= max(float(np.linalg.norm(fwd)), 1e-12)
        right = np.cross(fwd, np.asarray(self.up, dtype=float))
        n = float(np.linalg.norm(right))
        right = right / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])
        true_up = np.cross(right, fwd)
        d = np.asarray(pts, dtype=float) - pos
        depth = d @ fwd
        t = math.tan(0.5 * self.fov_rad)
        aspect = self.width_px / max(self.height_px, 1.0)
        safe = np.where(depth > 1e-12, depth, 1e-12)
        ndc_x = (d @ right) / (safe * t * aspect)
        ndc_y = (d @ true_up) / (safe * t)
        px = np.stack([(ndc_x + 1) / 2 * self.width_px, (1 - ndc_y) / 2 * self.height_px], -1)
        return px, depth > 1e-12


def label_box(anchor_px: Sequence[float], text: str, scale: float, anchor: str,
              gap_px: float = 6.0) -> tuple[float, float, float, float]:
    """``(x0, y0, x1, y1)`` screen box of a label of ``text`` at ``anchor`` of its point."""
    em = EM_PX * scale
    w = CHAR_EM * em * max(len(text), 1) + 4.0
    h = 1.25 * em
    x, y = float(anchor_px[0]), float(anchor_px[1])
    if anchor == "bottom-center":  # the label's bottom edge at the point: above it
        return (x - w / 2, y - gap_px - h, x + w / 2, y - gap_px)
    if anchor == "top-center":
        return (x - w / 2, y + gap_px, x + w / 2, y + gap_px + h)
    if anchor == "top-right":  # the label's top right corner at the point: below left
        return (x - w, y + gap_px, x, y + gap_px + h)
    if anchor == "center-left":  # the label's left edge at the point: right of it
        return (x + gap_px, y - h / 2, x + gap_px + w, y + h / 2)
    return (x - gap_px - w, y - h / 2, x - gap_px, y + h / 2)


def _overlaps(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


@dataclass(frozen=True)
class Placement:
    visible: bool
    anchor: str
    box: tuple[float, float, float, float] | None = None


def declutter(points_world: np.ndarray, texts: Sequence[str], priority: Sequence[int],
              view: CameraView, scale: float,
              blocked: Sequence[tuple[float, float, float, float]] = ()) -> list[Placement]:
    """Anchors (and visibility) for labels of ``texts`` at ``points_world`` (N, 3) so no
    two overlap on screen; lower ``priority`` is placed first. ``blocked`` are screen boxes
    to keep clear (the key). Points behind the camera or off screen get hidden labels.

    >>> v = CameraView((0, 0, 10), (0, 0, 0), (0, 1, 0), math.radians(60), 800, 600)
    >>> p = declutter(np.array([[0, 0, 0], [0.01, 0, 0], [3, 0, 0]]), ["saddle a"] * 3,
    ...               [0, 1, 2], v, 1.0)
    >>> [(q.visible, q.anchor) for q in p]
    [(True, 'bottom-center'), (True, 'top-center'), (True, 'bottom-center')]
    """
    px, front = view.project(np.asarray(points_world, dtype=float).reshape(-1, 3))
    placed: list[tuple[float, float, float, float]] = list(blocked)
    out: list[Placement | None] = [None] * len(texts)
    for i in sorted(range(len(texts)), key=lambda k: (priority[k], k)):
        x, y = px[i]
        on_screen = bool(front[i]) and -50 <= x <= view.width_px + 50 and \
            -50 <= y <= view.height_px + 50
        if not on_screen:
            out[i] = Placement(False, ANCHORS[0])
            continue
        for anchor in ANCHORS:
            box = label_box(px[i], texts[i], scale, anchor)
            if not any(_overlaps(box, other) for other in placed):
                placed.append(box)
                out[i] = Placement(True, anchor, box)
                break
        else:
            out[i] = Placement(False, ANCHORS[0])
    return [p if p is not None else Placement(False, ANCHORS[0]) for p in out]
