"""Scene keys, outcomes and critical-point kinds in words, with their units, for plots.

A plot says ``k_t (vortex gain)``, not ``field.k_t``, and ``reached the goal``, not
``reached_goal``. Units are the shipped scenes' (metres, seconds: docs/design.md, "The field");
a key this module does not know is shown as it is.

>>> parameter_label("field.k_t")
'k_t (vortex gain)'
>>> parameter_label("obstacles.1.position.0")
'obstacle 1: x (m)'
>>> parameter_label("robot.sensor_range")
'sensor range (m)'
>>> outcome_label("stuck:saddle"), outcome_label("reached_goal")
('stuck at a saddle', 'reached the goal')
>>> parameter_value_text("robot.sensor_range", None)
'none (every obstacle sensed)'
"""

from __future__ import annotations

LENGTH_UNIT = "m"
"""The scenes' length unit (every shipped scene is in metres)."""

# (words, unit): unit "" for a pure number.
_KEYS: dict[str, tuple[str, str]] = {
    "field.k_t": ("k_t (vortex gain)", ""),
    "field.uniform_speed": ("U (uniform flow speed", "m/s"),
    "field.uniform_angle_deg": ("uniform flow direction", "deg"),
    "goal.k_g": ("k_g (goal gain", "m²/s"),
    "goal.k": ("k (goal shape constant", "1/m²"),
    "goal.radius": ("goal arrival radius", "m"),
    "goal.position.0": ("goal x", "m"),
    "goal.position.1": ("goal y", "m"),
    "robot.position.0": ("robot start x", "m"),
    "robot.position.1": ("robot start y", "m"),
    "robot.heading_deg": ("robot start heading", "deg"),
    "robot.max_speed": ("robot maximum speed", "m/s"),
    "robot.sensor_range": ("sensor range", "m"),
    "robot.sensor_fade": ("sensor fade width", "m"),
    "robot.sensor_noise": ("sensor noise (standard deviation", "m"),
    "robot.radius": ("robot radius", "m"),
    "robot.wheelbase": ("wheelbase l", "m"),
    "robot.track": ("track d", "m"),
    "robot.wheel_radius": ("wheel radius r", "m"),
    "robot.max_steer_deg": ("maximum steering angle", "deg"),
    "robot.max_steer_rate_deg": ("maximum steering rate", "deg/s"),
    "robot.steer_gain": ("steering gain", "1/s"),
    "robot.max_accel": ("maximum acceleration", "m/s²"),
    "human.position.0": ("human start x", "m"),
    "human.position.1": ("human start y", "m"),
    "human.speed": ("human walking speed", "m/s"),
    "human.follow_distance": ("follow distance", "m"),
    "human.safety_distance": ("safety distance", "m"),
    "human.attraction_gain": ("k_h (human attraction gain", "m²/s"),
    "human.attraction_k": ("k_a (human attraction shape", "1/m²"),
    "human.repulsion": ("q_h (human repulsion", "m²/s"),
    "human.radius": ("human radius", "m"),
    "simulation.duration": ("run duration", "s"),
    "simulation.dt": ("time step", "s"),
}
_OBSTACLE_KEYS: dict[str, tuple[str, str]] = {
    "q": ("q (source strength", "m²/s"),
    "circulation": ("c (circulation", ""),
    "radius": ("radius", "m"),
    "position.0": ("x", "m"),
    "position.1": ("y", "m"),
}
_NONE_MEANS = {"robot.sensor_range": "none (every obstacle sensed)",
               "robot.sensor_fade": "none (the default fade)"}

OUTCOME_WORDS = {
    "running": "still running",
    "reached_goal": "reached the goal",
    "stuck": "stuck",
    "stuck:saddle": "stuck at a saddle",
    "stuck:trap": "stuck in a trap",
    "stuck:short_of_goal": "stuck short of the goal",
    "collision": "collision",
    "timeout": "timed out",
}
"""The outcomes (``qhcore.sim.STATUS_NAMES``, sweep's ``stuck:KIND`` categories) in words."""

EVENT_WORDS = {"saddle-node": "saddle-node", "saddle-saddle": "saddle-saddle"}
CHANGE_WORDS = {"vanish": "meet and vanish", "appear": "appear",
                "cross": "meet and leave in new directions"}


def _with_unit(words: str, unit: str) -> str:
    if words.count("(") > words.count(")"):  # "k_g (goal gain" + ", m²/s)"
        return f"{words}, {unit})" if unit else f"{words})"
    return f"{words} ({unit})" if unit else words


def parameter_label(key: str) -> str:
    """A scene key path (``field.k_t``, ``obstacles.0.q``) in words with its unit."""
    if key in _KEYS:
        return _with_unit(*_KEYS[key])
    parts = key.split(".")
    if len(parts) >= 3 and parts[0] == "obstacles" and parts[1].isdigit():
        rest = ".".join(parts[2:])
        if rest in _OBSTACLE_KEYS:
            words, unit = _OBSTACLE_KEYS[rest]
            return f"obstacle {parts[1]}: {_with_unit(words, unit)}"
    return key


def parameter_symbol(key: str) -> str:
    """The short name of a key for a panel title (``k_t``, ``sensor range``)."""
    label = parameter_label(key)
    return label.split(" (")[0]


def parameter_value_text(key: str, value: float | None) -> str:
    """A parameter's value in words (``None`` is "none", with what it means)."""
    if value is None:
        return _NONE_MEANS.get(key, "none")
    unit = _KEYS.get(key, ("", ""))[1]
    return f"{value:g} {unit}".rstrip()


def outcome_label(name: str) -> str:
    """An outcome (``reached_goal``, ``stuck:saddle``) in words."""
    if name in OUTCOME_WORDS:
        return OUTCOME_WORDS[name]
    if name.startswith("stuck:"):
        return "stuck (" + name.split(":", 1)[1].replace("_", " ") + ")"
    return name.replace("_", " ")
