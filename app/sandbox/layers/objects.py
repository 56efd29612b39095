"""The objects layer (``/objects``): obstacles (black squares as in the paper, or
cylinders), the goal with its arrival circle, the human with its path and follow/safety
circles, the robot's start. The selected object is orange; a click on an object selects
it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from app.sandbox.layers.context import DrawContext, Layer, drop, live
from app.sandbox.layers.shapes import circle_segments, octahedron
from app.sandbox.selection import Target
from app.sandbox.surface import HeightMap
from qhcore.scene import Scene

__all__ = ["SELECTED_RGB", "ObjectNodes", "ObjectsLayer", "draw_objects"]

SELECTED_RGB = (230, 130, 0)
"""The selected object is drawn orange."""
HUMAN_NODE = "/objects/human"


@dataclass
class ObjectNodes:
    """Scene-object handles; moved in place while their structure (count, sizes, style,
    selection) is unchanged, since creating viser nodes costs about a millisecond each."""

    key: tuple[object, ...] | None = None
    handles: dict[str, viser.SceneNodeHandle] = field(default_factory=dict)
    frame: viser.FrameHandle | None = None
    positions: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Where each node was last put (nobody else moves them)."""


def _object_positions(scene: Scene, hm: HeightMap) -> dict[str, tuple[float, float, float]]:
    """Where each object node sits (x, y on the plane, z on the surface), units."""
    ext = scene.extent
    top = float(hm.z(np.array([hm.hi], dtype=np.float32))[0])
    out: dict[str, tuple[float, float, float]] = {}
    for i, ob in enumerate(scene.obstacles):
        out[f"/objects/obstacle_{i}"] = (ob.position[0], ob.position[1], top + 0.015 * ext)
    named = [("goal", scene.goal), ("human", scene.human), ("robot_start", scene.robot)]
    pts = [(n, o.position) for n, o in named if o is not None]
    if pts:
        z = hm.z_at(np.array([p for _, p in pts], dtype=np.float64))
        for (name, p), zi in zip(pts, z, strict=True):
            out[f"/objects/{name}"] = (float(p[0]), float(p[1]), float(zi))
    return out


def _objects_key(scene: Scene, style: str, target: Target | None) -> tuple[object, ...]:
    return (style, target, tuple((o.shape, o.radius) for o in scene.obstacles),
            None if scene.goal is None else scene.goal.radius,
            None if scene.human is None else (scene.human.follow_distance,
                                              scene.human.safety_distance,
                                              scene.human.position, scene.human.waypoints),
            scene.robot is None, scene.extent)


def draw_objects(api: viser.SceneApi, nodes: ObjectNodes, scene: Scene, hm: HeightMap,
                 style: str, target: Target | None,
                 on_pick: Callable[[Target], None] | None = None) -> None:
    """Draw every object of ``scene`` on the surface ``hm``; ``target`` is orange;
    clicking an object calls ``on_pick(its target)``."""
    ext = scene.extent
    pos = _object_positions(scene, hm)
    key = _objects_key(scene, style, target)
    if key == nodes.key and all(name in nodes.handles for name in pos):
        for name, p in pos.items():  # only positions changed: move the nodes that moved
            if nodes.positions.get(name) != p:  # (viser's own check costs 20x more)
                nodes.handles[name].position = p
        nodes.positions = pos
        return
    nodes.key = key
    drop(nodes.frame)  # a removed obstacle, or the human of the previous scene
    nodes.frame = api.add_frame("/objects", show_axes=False)
    h: dict[str, viser.SceneNodeHandle] = {}

    def pickable(handle: Any, picked: Target) -> None:  # the handles that take clicks
        if on_pick is not None:
            handle.on_click(lambda _event: on_pick(picked))

    def colour(t: Target, rgb: tuple[int, int, int]) -> tuple[int, int, int]:
        return SELECTED_RGB if target == t else rgb

    for i, ob in enumerate(scene.obstacles):
        name = f"/objects/obstacle_{i}"
        r = max(ob.radius, 0.005 * ext)
        rgb = colour(Target.obstacle(i), (15, 15, 15))
        if style == "cylinder" or ob.shape == "circle":
            h[name] = api.add_cylinder(name, radius=r, height=0.03 * ext, color=rgb,
                                       position=pos[name])
        else:
            h[name] = api.add_box(name, color=rgb, dimensions=(2 * r, 2 * r, 0.03 * ext),
                                  position=pos[name])
        pickable(h[name], Target.obstacle(i))
    if scene.goal is not None:
        v, f = octahedron(0.025 * ext, 0.035 * ext)
        h["/objects/goal"] = api.add_frame("/objects/goal", show_axes=False,
                                           position=pos["/objects/goal"])
        diamond = api.add_mesh_simple(
            "/objects/goal/diamond", v, f, flat_shading=True, position=(0.0, 0.0, 0.035 * ext),
            color=colour(Target("goal"), (255, 215, 0)))
        pickable(diamond, Target("goal"))
        api.add_line_segments("/objects/goal/circle",
                              circle_segments(0.0, 0.0, scene.goal.radius, 0.005 * ext),
                              (255, 215, 0), thickness=2.0, thickness_units="screen")
    if scene.human is not None:
        hum = scene.human
        h[HUMAN_NODE] = api.add_frame(HUMAN_NODE, show_axes=False, position=pos[HUMAN_NODE])
        body_r = max(getattr(hum, "radius", 0.0) or 0.0, 0.006 * ext)
        body = api.add_cylinder("/objects/human/body", radius=body_r, height=0.025 * ext,
                                color=colour(Target("human"), (30, 200, 80)),
                                position=(0.0, 0.0, 0.0125 * ext))
        pickable(body, Target("human"))
        api.add_line_segments("/objects/human/follow", circle_segments(
            0.0, 0.0, hum.follow_distance, 0.004 * ext), (30, 200, 80),
            thickness=1.0, thickness_units="screen")
        api.add_line_segments("/objects/human/safety", circle_segments(
            0.0, 0.0, hum.safety_distance, 0.004 * ext), (230, 60, 60),
            thickness=1.0, thickness_units="screen")
        way = np.array([hum.position, *hum.waypoints], dtype=np.float64)
        if len(way) > 1:
            wz = hm.z_at(way) + 0.006 * ext
            p = np.c_[way, wz].astype(np.float32)
            api.add_line_segments("/objects/human_path", np.stack([p[:-1], p[1:]], 1),
                                  (30, 200, 80), thickness=2.0, thickness_units="screen")
    if scene.robot is not None:
        h["/objects/robot_start"] = api.add_icosphere(
            "/objects/robot_start", radius=0.012 * ext, position=pos["/objects/robot_start"],
            color=colour(Target("robot"), (120, 120, 255)), opacity=0.7)
        pickable(h["/objects/robot_start"], Target("robot"))
    nodes.handles = h
    nodes.positions = pos


class ObjectsLayer(Layer):
    def __init__(self) -> None:
        self.nodes = ObjectNodes()

    def draw(self, ctx: DrawContext) -> None:
        draw_objects(ctx.api, self.nodes, ctx.scene, ctx.frame.height,
                     ctx.snap.view.obstacle_style, ctx.snap.target,
                     on_pick=ctx.state.select_target)

    def human_node(self) -> viser.SceneNodeHandle | None:
        """The human's node (the robot layer moves it while the human walks)."""
        return self.nodes.handles.get(HUMAN_NODE)

    def close_up(self, ctx: DrawContext, on: bool) -> None:
        if live(self.nodes.frame):
            assert self.nodes.frame is not None
            self.nodes.frame.visible = not on
