"""``qh-sandbox simulate`` and ``qh-sandbox basin``: headless runs of a scene's robot.

``simulate SCENE [--duration S] [--dt S] [--k-t K] [--seed N] --json [--csv PATH]`` prints
the contract's JSON document (``qhcore.sim.summary``) and writes one CSV row per step::

    t,x,y,theta_rad,phi_rad,speed,human_x,human_y   (human_* empty without a human)

``basin SCENE [--resolution N] [--duration S] [--dt S] [--k-t K] --json [--png PATH]``
starts a robot at every node of an N x N grid over the bounds and prints the outcome per
start (``outcome`` rows indexed [iy][ix], ``time`` likewise, ``counts``), and writes the
map with the scene's bodies and goal drawn on it (:mod:`app.cli.basin_figure`: outcomes in
words, at print resolution) in the format of the suffix of ``--png`` (.png, .pdf, .svg; a
name without a suffix is a PNG; any other suffix is refused before any work). Without
matplotlib a PNG is still written, by a small built-in writer (bodies in black, the goal a
white diamond); a PDF or SVG then needs the ``study`` extra. Long runs draw a progress bar
with the time left on stderr.

Both refuse, in one line and before any work, a run over the interactive limits of
:mod:`app.cli.common` (``simulate``: steps; ``basin``: starts per side and starts x steps x
(obstacles + 1)) unless ``--allow-long`` is given, and an output path that is a folder.

Extra keys of the ``simulate`` document: ``stuck_kind`` ("saddle", "trap" or
"short_of_goal", null when the outcome is not "stuck"; :func:`qhcore.sim.stuck_kinds`) and
``goal_miss`` (the distance from the goal of the equilibrium where the robot is caught,
units; null when not stuck and in human runs). ``--seed`` (both commands) overrides the
scene's ``simulation.seed`` for ``robot.sensor_noise``; the document echoes it as ``seed``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import struct
import sys
import zlib
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from app.cli.basin_figure import basin_title, write_basin_plot
from app.cli.common import (
    HARD_BASIN_RESOLUTION,
    HARD_RUN_STEPS,
    MAX_BASIN_RESOLUTION,
    MAX_BASIN_WORK,
    MAX_RUN_STEPS,
    Progress,
    UsageError,
    check_cost,
    load_cli_scene,
    output_path,
)
from app.cli.plot_files import (
    PRINT_DPI,
    check_size,
    have_matplotlib,
    plot_path,
    require_matplotlib,
)
from app.cli.provenance import scene_provenance
from qhcore import sim
from qhcore.field import compile_field, inside_obstacles
from qhcore.scene import Scene

# Colours (RGB) of the built-in writer's outcome map: index = outcome code (0 unused); the
# Okabe-Ito colours of app.cli.plot_style.OUTCOME_STYLE.
OUTCOME_RGB = np.array([
    [255, 255, 255],  # running (not used in a finished map)
    [0, 158, 115],    # reached_goal: bluish green
    [230, 159, 0],    # stuck: orange
    [0, 114, 178],    # collision (or a start inside an obstacle): blue
    [153, 153, 153],  # timeout: grey
], dtype=np.uint8)
PROGRESS_MIN_WORK = 2_000_000
"""Robot-steps above which basin draws a progress bar."""
PROGRESS_MIN_STEPS = 15_000
"""Steps above which simulate draws a progress bar (about 3 s at 5000 steps/s)."""


def _scene_with_robot(name: str) -> Scene:
    scene = load_cli_scene(name)
    if scene.robot is None:
        raise UsageError(f"{name}: robot: the scene has no [robot] to simulate")
    return scene


def _timing(scene: Scene, args: argparse.Namespace, *, interactive: bool = True
            ) -> tuple[float, float]:
    """``(duration, dt)`` from the flags or the scene, refused over the step limits
    (``interactive``: also over :data:`MAX_RUN_STEPS` unless --allow-long)."""
    duration = args.duration or (scene.simulation.duration if scene.simulation else 30.0)
    dt = args.dt or (scene.simulation.dt if scene.simulation else 0.01)
    if dt > duration:
        raise UsageError(f"--dt: {dt} is longer than --duration {duration}")
    steps = duration / dt
    what = f"{duration:g} s in steps of {dt:g} s is {steps:.6g} steps"
    check_cost("--duration/--dt", what, steps, MAX_RUN_STEPS if interactive else math.inf,
               getattr(args, "allow_long", False), hard=HARD_RUN_STEPS)
    return duration, dt


def run_simulate(args: argparse.Namespace) -> int:
    scene = _scene_with_robot(args.scene)
    duration, dt = _timing(scene, args)
    if args.csv:
        output_path("--csv", args.csv)
    world = sim.build_world(scene, k_t=args.k_t, seed=args.seed)
    steps = max(1, round(duration / dt))
    progress = Progress(sys.stderr, "simulate") if steps >= PROGRESS_MIN_STEPS else None
    result = sim.simulate(world, duration, dt, progress=progress)
    if progress is not None:
        progress(1.0)  # also when the run ended early (the goal reached)
    doc = sim.summary(world, result.final)
    doc["seed"] = world.seed
    doc["duration"] = duration
    doc["dt"] = dt
    doc["steps"] = len(result.t) - 1
    if args.csv:
        try:
            with open(args.csv, "w", newline="", encoding="utf-8") as fh:
                _write_csv(fh, result)
        except OSError as err:
            raise UsageError(f"--csv: {args.csv}: {err.strerror or err}") from None
        doc["csv"] = str(args.csv)
    doc["provenance"] = scene_provenance("simulate", args, scene)
    if args.json:
        print(json.dumps(doc))
    else:
        print(_text_summary(doc))
    return 0


def _write_csv(fh: TextIO, result: sim.RunResult) -> None:
    w = csv.writer(fh)
    w.writerow(["t", "x", "y", "theta_rad", "phi_rad", "speed", "human_x", "human_y"])
    for i in range(len(result.t)):
        hx, hy = ("", "") if result.human is None else (
            f"{result.human[i, 0]:.9g}", f"{result.human[i, 1]:.9g}")
        x, y, th, ph = result.pose[i]
        w.writerow([f"{result.t[i]:.6f}", f"{x:.9g}", f"{y:.9g}", f"{th:.9g}", f"{ph:.9g}",
                    f"{result.speed[i]:.9g}", hx, hy])


def _text_summary(doc: dict[str, Any]) -> str:
    x, y = doc["final_position"]
    line = (f"{doc['outcome']} at t = {doc['time']:.2f} s, final position ({x:.4f}, {y:.4f}), "
            f"speed {doc['final_speed']:.4g}")
    if doc.get("stuck_kind") is not None:
        line += f" (stuck at a {doc['stuck_kind'].replace('_', ' ')}"
        if doc["stuck_kind"] == "short_of_goal":
            line = line.replace("at a short of goal", "short of the goal")
        if doc.get("goal_miss") is not None:
            line += f", {doc['goal_miss']:.4g} from the goal"
        line += ")"
    if doc.get("r_min") is not None:
        line += f", R_min = {doc['r_min']:.3f}"
    if doc["human"] is not None:
        h = doc["human"]
        line += (f"; human: first seen at {h['first_detection_time']} s, "
                 f"band fraction {h['band_fraction']}")
    return line


_Progress = Progress  # (the name basin's bar had)


def run_basin(args: argparse.Namespace) -> int:
    scene = _scene_with_robot(args.scene)
    n = args.resolution
    if not 2 <= n <= HARD_BASIN_RESOLUTION:
        raise UsageError(f"--resolution: must be between 2 and {HARD_BASIN_RESOLUTION}, "
                         f"got {n}")
    check_cost("--resolution", f"{n} starts per side", n, MAX_BASIN_RESOLUTION,
               getattr(args, "allow_long", False))
    duration, dt = _timing(scene, args, interactive=False)
    steps = duration / dt
    terms = len(scene.obstacles) + 1
    check_cost("--resolution/--duration", f"{n} x {n} starts x {steps:.6g} steps x {terms} "
               f"(obstacles + 1) is {n * n * steps * terms:.3g}", n * n * steps * terms,
               MAX_BASIN_WORK, getattr(args, "allow_long", False))
    png_fmt = "png"
    if args.png:
        png_fmt = plot_path("--png", args.png)[1]
        if png_fmt != "png" or not have_matplotlib():
            require_matplotlib(f"basin --png (a .{png_fmt} file)")
        check_size(None, getattr(args, "dpi", PRINT_DPI))
    world = sim.build_world(scene, k_t=args.k_t, seed=args.seed)
    work = n * n * steps
    progress = Progress(sys.stderr, "basin") if work >= PROGRESS_MIN_WORK else None
    result = sim.basin_map(world, n, duration, dt, progress=progress)
    if progress is not None:
        progress(1.0)
    doc: dict[str, Any] = {
        "resolution": args.resolution,
        "bounds": [list(b) for b in scene.bounds],
        "duration": duration,
        "dt": dt,
        "k_t": world.field.k_t,
        "seed": world.seed,
        "xs": result.xs.tolist(),
        "ys": result.ys.tolist(),
        "counts": result.counts(),
        "outcome_names": list(sim.STATUS_NAMES),
        "outcome": [[sim.STATUS_NAMES[c] for c in row] for row in result.outcome.tolist()],
        "time": [[round(t, 6) if math.isfinite(t) else None for t in row]
                 for row in result.time.tolist()],
    }
    if args.png:
        try:
            doc["png_writer"] = write_outcome_png(
                Path(args.png), result, scene=scene, fmt=png_fmt,
                dpi=getattr(args, "dpi", PRINT_DPI),
                title=basin_title(scene, world.field.k_t, duration))
        except OSError as err:
            raise UsageError(f"--png: {args.png}: {err.strerror or err}") from None
        doc["png"] = str(args.png)
    doc["provenance"] = scene_provenance("basin", args, scene)
    if args.json:
        print(json.dumps(doc))
    else:
        print(", ".join(f"{k}: {v}" for k, v in doc["counts"].items()))
    return 0


def outcome_image(result: sim.BasinResult, scale: int | None = None,
                  scene: Scene | None = None) -> NDArray[np.uint8]:
    """(H, W, 3) RGB image of the outcome map, y up (row 0 is the top), each cell a
    ``scale x scale`` block (default: at least 400 px wide); with ``scene``, its bodies in
    black and its goal as a white diamond with a black edge."""
    n = result.outcome.shape[1]
    scale = scale or max(1, math.ceil(400 / n))
    rgb = OUTCOME_RGB[np.clip(result.outcome, 0, len(OUTCOME_RGB) - 1)][::-1]
    img = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    if scene is None:
        return img
    # Pixel centres in scene units: each start is the centre of its cell.
    xs, ys = result.xs, result.ys
    dx = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    dy = float(ys[1] - ys[0]) if len(ys) > 1 else 1.0
    h, w, _ = img.shape
    px = xs[0] + ((np.arange(w) + 0.5) / scale - 0.5) * dx
    py = ys[-1] - ((np.arange(h) + 0.5) / scale - 0.5) * dy
    pts = np.stack(np.broadcast_arrays(px[None, :], py[:, None]), axis=-1)
    if scene.obstacles:
        img[inside_obstacles(compile_field(scene), pts)] = 0
    if scene.goal is not None:
        gx, gy = scene.goal.position
        half = max(scene.goal.radius, 4 * max(dx, dy) / scale)
        d = (np.abs(pts[..., 0] - gx) + np.abs(pts[..., 1] - gy)) / half
        img[d <= 1.0] = 0
        img[d <= 0.7] = 255
    return img


def write_png_rgb(path: Path, rgb: NDArray[np.uint8]) -> None:
    """Write an (H, W, 3) uint8 image as a PNG with zlib only (no matplotlib)."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rgb.reshape(h, w * 3)], axis=1)

    def chunk(tag: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + tag + data
                + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF))

    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw.tobytes(), 9)) + chunk(b"IEND", b""))
    path.write_bytes(png)


def write_outcome_png(path: Path, result: sim.BasinResult, *, use_matplotlib: bool = True,
                      scene: Scene | None = None, fmt: str = "png", title: str = "",
                      dpi: float = PRINT_DPI) -> str:
    """Write the outcome map (with ``scene``'s bodies and goal) as ``fmt``; returns
    ``"matplotlib"`` or ``"builtin"`` (the writer used: a PNG without matplotlib)."""
    if use_matplotlib and have_matplotlib():
        require_matplotlib("basin --png")
        write_basin_plot(path, fmt, result, scene, dpi=dpi, title=title)
        return "matplotlib"
    write_png_rgb(path, outcome_image(result, scene=scene))
    return "builtin"
