"""The plots' colours, markers and dash patterns: readable in greyscale and for colour-blind
readers.

Categories use the Okabe-Ito palette (Okabe & Ito, "Color Universal Design", 2002) and
never colour alone: each critical-point kind has its own marker shape and dash pattern,
each outcome its own hatch, marker and dash pattern. Surfaces use the perceptually uniform
maps cividis (the potential) and viridis (log speed), whose lightness rises monotonically.
"""

from __future__ import annotations

from dataclasses import dataclass

OKABE_ITO = {
    "black": "#000000",
    "orange": "#E69F00",
    "sky blue": "#56B4E9",
    "bluish green": "#009E73",
    "yellow": "#F0E442",
    "blue": "#0072B2",
    "vermillion": "#D55E00",
    "reddish purple": "#CC79A7",
    "grey": "#999999",
}

Dash = str | tuple[int, tuple[int, ...]]


@dataclass(frozen=True)
class CategoryStyle:
    """How one category is drawn: colour, marker, dash pattern and (areas) hatch."""

    colour: str
    marker: str
    dash: Dash
    hatch: str = ""


KIND_STYLE: dict[str, CategoryStyle] = {
    "saddle": CategoryStyle(OKABE_ITO["vermillion"], "X", "-"),
    "stable node": CategoryStyle(OKABE_ITO["blue"], "o", (0, (5, 2))),
    "unstable node": CategoryStyle(OKABE_ITO["orange"], "s", (0, (5, 1, 1, 1))),
    "stable focus": CategoryStyle(OKABE_ITO["bluish green"], "^", (0, (1, 1))),
    "unstable focus": CategoryStyle(OKABE_ITO["reddish purple"], "v", (0, (3, 1, 1, 1, 1, 1))),
    "center": CategoryStyle(OKABE_ITO["sky blue"], "P", (0, (8, 2))),
    "degenerate": CategoryStyle(OKABE_ITO["black"], "h", (0, (2, 2))),
}
"""Critical-point kinds (:data:`qhcore.critical.KINDS`): marker in maps, line in traces."""

OUTCOME_STYLE: dict[str, CategoryStyle] = {
    "reached_goal": CategoryStyle(OKABE_ITO["bluish green"], "o", "-", ""),
    "stuck": CategoryStyle(OKABE_ITO["orange"], "s", (0, (5, 2)), "//"),
    "stuck:saddle": CategoryStyle(OKABE_ITO["vermillion"], "X", (0, (5, 1, 1, 1)), "xx"),
    "stuck:trap": CategoryStyle(OKABE_ITO["reddish purple"], "v", (0, (1, 1)), "\\\\"),
    "stuck:short_of_goal": CategoryStyle(OKABE_ITO["yellow"], "^", (0, (3, 1, 1, 1, 1, 1)),
                                         ".."),
    "collision": CategoryStyle(OKABE_ITO["blue"], "D", (0, (8, 2)), "++"),
    "timeout": CategoryStyle(OKABE_ITO["grey"], "P", (0, (2, 2)), "--"),
    "running": CategoryStyle("#FFFFFF", "o", "-", ""),
}
"""Outcomes (``qhcore.sim.STATUS_NAMES`` and sweep's ``stuck:KIND``)."""
OTHER_STYLE = CategoryStyle("#555555", "*", (0, (1, 2)), "oo")

ROBOT_COLOUR = OKABE_ITO["blue"]
HUMAN_COLOUR = OKABE_ITO["vermillion"]
BODY_COLOUR = OKABE_ITO["black"]
SENSOR_COLOUR = "#444444"
STREAM_COLOUR = "#1a1a1a"
PHI_CMAP = "cividis"
SPEED_CMAP = "viridis"


def outcome_style(name: str) -> CategoryStyle:
    return OUTCOME_STYLE.get(name, OTHER_STYLE)


def kind_style(kind: str) -> CategoryStyle:
    return KIND_STYLE.get(kind, OTHER_STYLE)
