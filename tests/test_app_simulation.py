"""The sandbox's simulation runner: the banner says what happened, clears when the robot
moves on, and says what happens next (it once kept "stuck at a saddle" after the escape)."""

from __future__ import annotations

from app.sandbox.simulation import SimRunner
from qhcore.scene import parse_scene, resolve_scene


def _run_until(runner: SimRunner, cond, max_steps: int = 20000) -> int:  # type: ignore[no-untyped-def]
    for i in range(max_steps):
        if cond():
            return i
        runner.step()
    raise AssertionError("the condition never held")


def test_stuck_at_the_saddle_then_escape_then_the_goal() -> None:
    scene = resolve_scene("fig4_holonomic_trapped_kt0")
    r = SimRunner(scene)
    _run_until(r, lambda: r.shown is not None)
    assert r.shown == "stuck" and r.stuck_kind == "saddle"
    assert r.banner is not None and "saddle" in r.banner and r.events == 1
    raised = scene.with_updates(field={**scene.field.model_dump(), "k_t": 0.5})
    r.update_scene(raised, scene)  # the student raises k_t while it is stuck
    _run_until(r, lambda: r.shown is None)  # it moves on: the banner clears
    assert r.banner is None
    _run_until(r, lambda: r.shown is not None)
    assert r.shown == "reached_goal" and r.banner == "reached the goal" and r.events == 2
    assert r.outcome == "stuck"  # the contract's latched outcome (simulate --json) stays


def test_short_of_the_goal_says_how_far() -> None:
    """An obstacle by the goal pushes the goal's stable point out of its arrival radius."""
    scene = parse_scene({
        "name": "short", "bounds": [[-1.5, -2.0], [1.5, 1.5]],
        "goal": {"position": [0.0, 1.0], "k": 4.0, "radius": 0.05},
        "obstacles": [{"position": [0.3, 1.0], "q": 0.1, "radius": 0.05}],
        "robot": {"position": [0.0, -1.0], "max_speed": 0.3}})
    r = SimRunner(scene)
    _run_until(r, lambda: r.shown is not None)
    assert r.shown == "stuck" and r.stuck_kind == "short_of_goal"
    assert r.banner is not None and "short of the goal" in r.banner
    assert 0.05 < r.goal_miss < 0.2 and f"{r.goal_miss:.3g}" in r.banner
