"""Scene key paths (qhcore.keys): both spellings, every item, errors that name the key."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as hs

from qhcore.keys import KeyPath, KeyPathError, scene_value, set_in, with_value
from qhcore.scene import SceneError, parse_scene

SCENE = parse_scene({
    "name": "t", "bounds": [[-2, -2], [2, 2]], "field": {"k_t": 0.5},
    "goal": {"position": [0, 1]},
    "obstacles": [{"position": [-0.5, 0], "q": 0.2}, {"position": [0.5, 0], "q": 0.3}],
})

names = hs.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,6}", fullmatch=True)
parts = hs.lists(hs.one_of(names, hs.integers(0, 999)), max_size=5)


@given(first=names, rest=parts)
def test_both_spellings_read_the_same_and_print_bracketed(first: str, rest: list) -> None:
    dotted = first + "".join(f".{p}" for p in rest)
    bracketed = first + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in rest)
    assert KeyPath.parse(dotted) == KeyPath.parse(bracketed)
    assert str(KeyPath.parse(dotted)) == bracketed
    assert KeyPath.parse(str(KeyPath.parse(dotted))) == KeyPath.parse(dotted)


@pytest.mark.parametrize("text", ["", ".k_t", "field.", "field..k_t", "obstacles[x].q",
                                  "obstacles[0", "0.q", "field.k t", "field.k_t;rm"])
def test_malformed_paths_are_refused_with_the_path_named(text: str) -> None:
    with pytest.raises(KeyPathError, match="expected keys joined by dots"):
        KeyPath.parse(text)


def test_values_by_either_spelling() -> None:
    assert scene_value(SCENE, "field.k_t") == 0.5
    assert scene_value(SCENE, "obstacles[1].q") == scene_value(SCENE, "obstacles.1.q") == 0.3
    assert scene_value(SCENE, "obstacles.1.position.0") == 0.5
    assert scene_value(SCENE, "goal.position[1]") == 1.0


def test_a_key_after_a_list_sets_every_item() -> None:
    s = with_value(SCENE, "obstacles.q", -0.1)
    assert [o.q for o in s.obstacles] == [-0.1, -0.1]
    assert [o.q for o in with_value(SCENE, "obstacles[0].q", 0.7).obstacles] == [0.7, 0.3]
    assert SCENE.obstacles[0].q == 0.2  # scenes are frozen: a new one is returned


@pytest.mark.parametrize(("path", "problem"), [
    ("obstacles[2].q", "obstacles has 2 items"),
    ("field.kt", "no key 'kt' in field"),
    ("robot.max_speed", "no [robot]"),
    ("goal.position", "not a number"),
    ("field.k_t.x", "field.k_t is a number"),
    ("goal.position[2]", "goal.position has 2 items"),
])
def test_a_path_that_names_nothing_says_why(path: str, problem: str) -> None:
    with pytest.raises(KeyPathError, match=problem.replace("[", r"\[")) as err:
        scene_value(SCENE, path)
    assert str(err.value).startswith(str(KeyPath.parse(path)))


def test_an_edited_scene_is_validated_again() -> None:
    with pytest.raises(SceneError, match=r"goal\.position: .* lies inside obstacles\[0\]"):
        with_value(with_value(SCENE, "obstacles[0].position[0]", 0.0),
                   "obstacles.0.position.1", 1.0)
    with pytest.raises(SceneError, match=r"goal\.k_g"):
        with_value(SCENE, "goal.k_g", -1.0)


def test_set_in_edits_a_dict_in_place() -> None:
    data = SCENE.model_dump(mode="python")
    set_in(data, "obstacles.1.position.1", 0.25)
    assert data["obstacles"][1]["position"] == [0.5, 0.25]
    assert parse_scene(data).obstacles[1].position == (0.5, 0.25)
