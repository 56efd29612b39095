"""qhcore._models: the shared model base, number types and the one formatter of
validation errors (scene and study files both use it)."""

from __future__ import annotations

import math

import pytest
from pydantic import Field, ValidationError, model_validator

from qhcore._models import MAX_MAGNITUDE, Finite, Frozen, Positive, Vec2, finite, one_line


class Inner(Frozen):
    size: Positive = 1.0


class Outer(Frozen):
    inner: Inner = Inner()
    items: tuple[Inner, ...] = ()
    points: tuple[Vec2, ...] = ()
    table: dict[str, Finite] = Field(default_factory=dict)
    low: Finite = 0.0
    high: Finite = 1.0

    @model_validator(mode="after")
    def _ordered(self) -> Outer:
        if self.low > self.high:
            raise ValueError(f"low: {self.low} is above high {self.high}")
        return self


KEYS = frozenset({"inner", "items", "points", "table", "low", "high", "size"})


def message(data: object, named: frozenset[str] = frozenset()) -> str:
    with pytest.raises(ValidationError) as info:
        Outer.model_validate(data)
    return one_line(info.value, "f.toml", KEYS, named=named)


@pytest.mark.parametrize(("data", "expected"), [
    ({"inner": {"size": 0}}, "f.toml: inner.size: Input should be greater than 0"),
    ({"items": [{}, {"size": -1}]}, "f.toml: items[1].size: Input should be greater than 0"),
    ({"points": [[0, 1], [math.nan, 0]]},
     "f.toml: points[1][0]: Input should be a finite number"),
    ({"colour": 1}, "f.toml: colour: unknown key"),
    ({"inner": {"colour": 1}}, "f.toml: inner.colour: unknown key"),
    ({"low": 2e9}, f"f.toml: low: 2e+09 is out of range (|value| <= {MAX_MAGNITUDE:g})"),
    ({"low": 2, "high": 1}, "f.toml: low: 2.0 is above high 1.0"),
])
def test_the_key_as_the_file_spells_it(data: object, expected: str) -> None:
    assert message(data) == expected


def test_more_errors_are_counted_and_the_whole_document_named() -> None:
    assert message({"low": "a", "high": "b"}).endswith("(and 1 more)")
    with pytest.raises(ValidationError) as info:
        Outer.model_validate(3)
    assert one_line(info.value, "f.toml", KEYS, whole="<study>").startswith("f.toml: <study>: ")


def test_names_a_file_chooses_are_kept_only_under_named_tables() -> None:
    assert message({"table": {"my.key": "x"}}).startswith("f.toml: table: ")
    assert message({"table": {"my.key": "x"}}, named=frozenset({"table"})).startswith(
        "f.toml: table.my.key: Input should be a valid number")


def test_control_characters_never_break_the_line() -> None:
    text = message({"inner": {"bad\nkey": 1}})
    assert "\n" not in text and "bad\\nkey" in text


def test_finite() -> None:
    assert finite(1.5) == 1.5
    for bad in (math.inf, math.nan, -2 * MAX_MAGNITUDE):
        with pytest.raises(ValueError):
            finite(bad)
