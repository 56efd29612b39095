"""What the frozen pydantic models of qhcore share: the base, the number types and the one
formatter of validation errors (scene files, :mod:`qhcore.scene`; study files,
:mod:`qhcore.study`).

Every message a file's problem gets is one line, ``SOURCE: KEY: PROBLEM``, naming the key
as the file spells it (``obstacles[1].q``): :func:`one_line`.

>>> from pydantic import ValidationError
>>> class Box(Frozen):
...     side: Positive
>>> try:
...     Box.model_validate({"side": -1})
... except ValidationError as err:
...     print(one_line(err, "box.toml", frozenset({"side"})))
box.toml: side: Input should be greater than 0
"""

from __future__ import annotations

import math
import re
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

__all__ = ["MAX_MAGNITUDE", "Finite", "Frozen", "NonNegative", "Positive", "Vec2", "finite",
           "one_line", "shown"]

MAX_MAGNITUDE = 1e9
"""Largest |value| a scene number may have: beyond it products in the field (q / r^2 near
a centre, the Jacobian's squares) could overflow, so such input is refused up front."""


def finite(x: float) -> float:
    """``x`` if it is finite and within :data:`MAX_MAGNITUDE`; else a ValueError saying so."""
    if not math.isfinite(x):
        raise ValueError("must be a finite number")
    if abs(x) > MAX_MAGNITUDE:
        raise ValueError(f"{x:g} is out of range (|value| <= {MAX_MAGNITUDE:g})")
    return x


Finite = Annotated[float, AfterValidator(finite)]
Positive = Annotated[float, Field(gt=0), AfterValidator(finite)]
NonNegative = Annotated[float, Field(ge=0), AfterValidator(finite)]
Vec2 = tuple[Finite, Finite]
"""A point ``(x, y)`` in scene units."""


class Frozen(BaseModel):
    """The base of every file model: immutable, unknown keys refused, no inf or nan, field
    docstrings as descriptions (they reach the JSON Schemas)."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", allow_inf_nan=False, use_attribute_docstrings=True
    )


def shown(text: str, limit: int = 60) -> str:
    r"""A key or value from a file as it may appear in a one-line message: control
    characters escaped (a newline would break the line), at most ``limit`` characters.

    >>> print(shown("a\nb"), shown("x" * 100)[-5:])
    a\nb xx...
    """
    if not text.isprintable():
        text = text.encode("unicode_escape").decode("ascii")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _loc(loc: tuple[int | str, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + shown(str(part))
    return out


_INNER = re.compile(r"^([A-Za-z_][\w.\[\]]*): (.*)$")


def one_line(err: ValidationError, source: str, keys: frozenset[str], *,
             whole: str = "<scene>", named: frozenset[str] = frozenset()) -> str:
    """``SOURCE: KEY: PROBLEM`` for the first error of ``err`` (and how many more).

    Parameters
    ----------
    err
        The error pydantic raised validating a file's document.
    source
        What the message names the file (its path, ``<scene>``, ...).
    keys
        Every key the file's models have, at any depth: pydantic puts tags of union arms
        and validators into an error's location (``function-after[...]``, ``float``,
        ``none``, class names); only the file's own keys and list indices are kept (and an
        unknown key, which is the problem).
    whole
        The key named when the problem is the whole document.
    named
        Top-level tables whose keys are names the file chooses (a study's
        ``[parameters]``): those names are kept too.

    Returns
    -------
    str
        One line. A model validator names its own key as ``"key: problem"``: that key is
        appended to the location.
    """
    first = err.errors()[0]
    raw = first["loc"]
    loc = tuple(p for n, p in enumerate(raw) if isinstance(p, int) or p in keys
                or (n == 1 and raw[0] in named)
                or (first["type"] == "extra_forbidden" and n == len(raw) - 1))
    msg = first["msg"]
    if first["type"] == "extra_forbidden":
        msg = "unknown key"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    key = _loc(loc)
    inner = _INNER.match(msg)
    if first["type"] == "value_error" and inner:
        key = f"{key}.{inner.group(1)}" if key else inner.group(1)
        msg = inner.group(2)
    more = f" (and {len(err.errors()) - 1} more)" if len(err.errors()) > 1 else ""
    return f"{source}: {key or whole}: {shown(msg, 300)}{more}"
