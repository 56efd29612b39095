"""What the plot tests read back from the files: the format by its magic bytes, a PNG's
size in pixels, an SVG's texts, element ids, marker shapes and path vertices."""

from __future__ import annotations

import re
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

SVG = "{http://www.w3.org/2000/svg}"
XLINK = "{http://www.w3.org/1999/xlink}"


def file_format(path: Path) -> str:
    """"png", "pdf" or "svg" from the file's first bytes (not its name), else "unknown"."""
    head = path.read_bytes()[:400]
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"%PDF-"):
        return "pdf"
    if head.lstrip().startswith(b"<?xml") and b"<svg" in head:
        return "svg"
    return "unknown"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels from the IHDR chunk."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def svg_root(path: Path) -> ET.Element:
    return ET.parse(path).getroot()


def svg_texts(path: Path) -> list[str]:
    """Every <text> element's text (matplotlib keeps text as text: svg.fonttype none)."""
    return ["".join(e.itertext()) for e in svg_root(path).iter(f"{SVG}text")]


def svg_groups(path: Path) -> dict[str, ET.Element]:
    """The <g> elements by id (the artists' gid)."""
    return {g.get("id", ""): g for g in svg_root(path).iter(f"{SVG}g") if g.get("id")}


def marker_shape(root: ET.Element, group: ET.Element) -> str:
    """The path data of the marker a group draws (its own <defs> path, or the one its
    <use> refers to): equal strings mean the same shape, whatever the colour."""
    defs = {p.get("id"): p.get("d", "") for p in root.iter(f"{SVG}path") if p.get("id")}
    for el in group.iter():
        if el.tag == f"{SVG}path" and el.get("id"):
            return el.get("d", "")
        if el.tag == f"{SVG}use":
            ref = el.get(f"{XLINK}href") or el.get("href") or ""
            return defs.get(ref.lstrip("#"), "")
    raise AssertionError("the group draws no marker")


def path_vertices(group: ET.Element) -> list[tuple[float, float]]:
    """The vertices (SVG units) of the first <path> of a group."""
    for el in group.iter(f"{SVG}path"):
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", el.get("d", ""))]
        return list(zip(nums[::2], nums[1::2], strict=True))
    raise AssertionError("the group has no path")


def svg_to_data(point: tuple[float, float], axes_box: list[tuple[float, float]],
                view: list[list[float]]) -> tuple[float, float]:
    """An SVG point inside the axes (whose background path is ``axes_box``) in the data
    units of ``view`` [[xmin, ymin], [xmax, ymax]] (SVG's y runs down)."""
    xs = [p[0] for p in axes_box]
    ys = [p[1] for p in axes_box]
    left, right, top, bottom = min(xs), max(xs), min(ys), max(ys)
    (x0, y0), (x1, y1) = view
    return (x0 + (point[0] - left) / (right - left) * (x1 - x0),
            y0 + (bottom - point[1]) / (bottom - top) * (y1 - y0))
