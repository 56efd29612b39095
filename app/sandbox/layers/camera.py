"""The camera layer: flights to the overview, the top view or a lesson's pose, what viser's
own *Reset View* returns to, and the close-up of a critical point (``/inspect``: a fine
log-speed surface round it, the other layers hidden while it lasts).

The poses themselves are pure functions (:mod:`app.sandbox.camera`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np
import viser

from app.sandbox.analysis import CriticalMarker
from app.sandbox.camera import (
    ViewPose,
    fit_clip,
    fly,
    interest_box,
    overview_pose,
    set_reset_pose,
    top_pose,
)
from app.sandbox.coords import places
from app.sandbox.layers.context import DrawContext, Layer, drop
from app.sandbox.markers import kind_rgb
from app.sandbox.state import Snapshot
from app.sandbox.surface import SurfaceMesh, local_surface, surface_glb
from qhcore.field import inside_obstacles
from qhcore.scene import CameraPose

__all__ = ["RESET_DELAY_S", "CameraLayer", "draw_close_up"]

RESET_DELAY_S = 0.15
"""Reset View's target follows a camera move this much later (a send window of its own)."""


def draw_close_up(api: viser.SceneApi, local: SurfaceMesh, point: CriticalMarker,
                  base_z: float, half_width: float) -> viser.FrameHandle:
    """The close-up: a fine log-speed surface around the point, the point on a stick
    through it, and the symmetry axis x = 0 across its top (the paper's Fig. 3 saddle
    sits 0.0025 off it); returns its frame."""
    frame = api.add_frame("/inspect", show_axes=False, position=(0.0, 0.0, base_z))
    api.add_glb("/inspect/surface", surface_glb(local),
                cast_shadow=False, receive_shadow=False)
    top = float(local.vertices[:, 2].max()) if len(local.vertices) else 0.0
    zmin = float(local.vertices[:, 2].min()) if len(local.vertices) else 0.0
    rgb = kind_rgb(point.kind)
    api.add_icosphere("/inspect/point", radius=0.03 * half_width, color=rgb,
                      position=(point.position[0], point.position[1], zmin))
    d = max(6, places(half_width, 3))
    api.add_label("/inspect/label", f"{point.kind} at ({point.position[0]:.{d}f}, "
                  f"{point.position[1]:.{d}f}); close-up of log10 |v|, +-{half_width:.3g}",
                  position=(point.position[0], point.position[1], top + 0.1 * half_width),
                  anchor="bottom-center")
    # under the surface, at its lowest height, the axis was hidden by the surface itself
    px, py = point.position
    api.add_line_segments("/inspect/stick", np.array([[[px, py, zmin], [px, py, top]]],
                          dtype=np.float32), rgb, thickness=3.0, thickness_units="screen")
    y0, y1 = py - half_width, py + half_width
    if abs(px) < half_width:
        api.add_line_segments("/inspect/axis", np.array([[[0, y0, top], [0, y1, top]]],
                              dtype=np.float32), (255, 255, 255), thickness=2.0,
                              thickness_units="screen")
        api.add_label("/inspect/axis_label", "x = 0", position=(0.0, y1, top),
                      anchor="bottom-center", font_screen_scale=0.7)
    return frame


class CameraLayer(Layer):
    """Camera moves and close-ups; ``others`` are the layers a close-up hides."""

    def __init__(self, others: Sequence[Layer] = ()) -> None:
        self.others = list(others)
        self.close_up_frame: viser.FrameHandle | None = None
        self._reset_poses: list[tuple[viser.ClientHandle, ViewPose]] = []
        self._reset_due = 0.0

    def draw(self, ctx: DrawContext) -> None:
        res, snap = ctx.frame, ctx.snap
        idx = snap.inspect_index
        point = res.critical[idx] if idx is not None and 0 <= idx < len(res.critical) \
            else None
        for layer in self.others:  # gizmos, bodies, axes and the robot would dwarf it
            layer.close_up(ctx, point is not None)
        drop(self.close_up_frame)  # e.g. the axis line of a previous close-up
        self.close_up_frame = None
        if point is None:
            if snap.camera_request is not None:
                self.fly(ctx, snap.camera_request)
            elif "camera" in ctx.changed and ctx.stats.camera == "inspect":
                self.fly(ctx, "overview")  # the close-up ended: back to the overview
            return
        scene = snap.scene
        sing = res.probe.singular_points()
        p = np.asarray(point.position)
        dist = float(np.min(np.linalg.norm(sing - p, axis=1))) if len(sing) else scene.extent
        # at least 3e-5 of the point's distance from the origin: the close-up's 61 nodes
        # stay some float32 steps apart (the browser draws in float32)
        half = max(min(0.25 * dist, 0.05 * scene.extent), 1e-6 * scene.extent,
                   3e-5 * float(np.max(np.abs(p))))
        local = local_surface(res.probe.velocity,
                              lambda pts: inside_obstacles(res.field, pts), point.position, half)
        base = ctx.height_at(point.position)
        self.close_up_frame = draw_close_up(ctx.api, local, point, base, half)
        if "camera" in ctx.changed or "inspect" in ctx.changed:
            zc = base + float(local.vertices[:, 2].mean())
            for cam in ctx.target.cameras():
                fit_clip(cam, scene.extent, close=3.0 * half)  # a close-up may be tiny
                # position first: setting it keeps the orientation and drags look_at along
                cam.position = (p[0], p[1] - 3.0 * half, zc + 2.5 * half)
                cam.look_at = (p[0], p[1], zc)
            ctx.stats.camera = "inspect"

    def pose(self, ctx: DrawContext, kind: str, cam: viser.CameraHandle | None) -> ViewPose:
        """The overview or top view for a camera's field of view and aspect."""
        res, snap = ctx.frame, ctx.snap
        pts = [c.position for c in res.critical if not c.inside_obstacle]
        robot = (ctx.runner.pose.x, ctx.runner.pose.y) if snap.scene.robot else None
        box = interest_box(snap.scene, pts, robot)
        fov, aspect = (cam.fov, cam.aspect) if cam is not None and cam.update_timestamp \
            else (math.radians(75.0), 1.0)
        relief = res.height.height_scale * res.height.z_extent
        if kind == "top":
            return top_pose(snap.scene, fov, aspect, box, relief)
        return overview_pose(snap.scene, fov, aspect, box, relief)

    def fly(self, ctx: DrawContext, request: object) -> None:
        """Fly every tab's camera to a lesson's pose, the overview or the top view."""
        for client in list(ctx.target.clients()):
            if isinstance(request, CameraPose):
                pose = (request.position, request.look_at)
                kind = "lesson"
            else:
                kind = str(request)
                pose = self.pose(ctx, kind, client.camera)
            fit_clip(client.camera, ctx.scene.extent)
            fly(client.camera, pose)
            ctx.stats.camera, ctx.stats.camera_pose = kind, pose
            # viser's own Reset View returns to this scene's overview; its target goes out
            # a little later, alone (see send_reset_poses)
            self._reset_poses = [(c, p) for c, p in self._reset_poses if c is not client]
            self._reset_poses.append((client, self.pose(ctx, "overview", client.camera)))
            self._reset_due = time.monotonic() + RESET_DELAY_S
            ctx.state.mark_later(RESET_DELAY_S)

    def send_reset_poses(self, snap: Snapshot, flush: Callable[[], None]) -> None:
        """Reset View's targets, once the move they belong to has gone out. viser's send
        buffer keeps only the newest unsent message of each kind, and the targets are the
        same message kinds as a move (marked initial): sent with the move they replaced it
        (the camera stayed in the last scene's place: an empty canvas) or were replaced."""
        if not self._reset_poses or snap.camera_request is not None or \
                time.monotonic() < self._reset_due:
            return
        for client, reset in self._reset_poses:
            set_reset_pose([client], reset)
        self._reset_poses = []
        flush()
