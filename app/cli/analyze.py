"""``qh-sandbox analyze SCENE [--k-t K] [--json]``: the field's critical points.

``--json`` prints one document, ``{"critical_points": [...]}``; each entry has
``position`` [x, y] (units), ``kind`` (one of :data:`qhcore.critical.KINDS`) and
``eigenvalues`` of the Jacobian dv/dp (1/s): two floats when they are real, or two
``[re, im]`` pairs (a conjugate pair, positive imaginary part first) when they are not.
Extra keys: ``residual_speed`` (|v| left after refinement, units/s) and
``inside_obstacle`` (the point lies inside an obstacle body: a real stagnation point of
the field that a robot cannot reach). Without ``--json``: a readable table.

Scenes with a robot also get ``sensed_critical_points``: the critical points of the field
the robot actually follows (its sensor range and fade, the human at its start as goal or
obstacle; :class:`qhcore.sensed.SensedField`), the same records plus ``trap`` (a stable
point that is not the goal's own node: where a robot can come to rest short of the goal).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, TextIO

from app.cli.common import load_cli_scene
from app.cli.provenance import scene_provenance
from qhcore import sim
from qhcore.critical import critical_points_to_json, find_critical_points
from qhcore.field import compile_field
from qhcore.sensed import SensedField


def _eig_text(eig: list[float] | list[list[float]]) -> str:
    parts = []
    for e in eig:
        if isinstance(e, list):
            parts.append(f"{e[0]:.6g}{e[1]:+.6g}i")
        else:
            parts.append(f"{e:.6g}")
    return ", ".join(parts)


def run_analyze(args: argparse.Namespace) -> int:
    """Run ``analyze`` for parsed ``args`` (``.scene``, ``.k_t``, ``.json``); exit status."""
    scene = load_cli_scene(args.scene)
    field = compile_field(scene, k_t=args.k_t)
    points = find_critical_points(field, scene.bounds)
    doc = critical_points_to_json(points)
    if scene.robot is not None:
        sensed = SensedField.from_world(sim.build_world(scene, k_t=args.k_t))
        doc["sensed_critical_points"] = critical_points_to_json(
            list(sensed.critical_points()))["critical_points"]
    doc["provenance"] = scene_provenance("analyze", args, scene)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    out = sys.stdout
    out.write(f"{scene.name}  (k_t = {field.k_t:g}, bounds {list(map(list, scene.bounds))})\n")
    _table(out, doc["critical_points"], "no critical points inside the bounds")
    if "sensed_critical_points" in doc:
        out.write("\nthe robot's field (what it senses; trap: a stable point that is not "
                  "the goal's node)\n")
        _table(out, doc["sensed_critical_points"],
               "no critical points of the robot's field inside the bounds")
    return 0


def _table(out: TextIO, records: list[dict[str, Any]], empty: str) -> None:
    if not records:
        out.write(empty + "\n")
        return
    out.write(f"{'#':>3}  {'x':>13}  {'y':>13}  {'kind':<15}  eigenvalues of dv/dp (1/s)\n")
    for i, cp in enumerate(records, 1):
        x, y = cp["position"]
        note = "  (inside an obstacle body)" if cp["inside_obstacle"] else ""
        if cp.get("trap"):
            note += "  TRAP"
        out.write(f"{i:>3}  {x:>13.9f}  {y:>13.9f}  {cp['kind']:<15}  "
                  f"{_eig_text(cp['eigenvalues'])}{note}\n")
