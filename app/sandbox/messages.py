"""The sandbox's one-line messages, formatted here and nowhere else.

A message is shown in the panel (under *Scene*) and as a notification in the tabs of its
sandbox. Refusals (a value the inbound gate ignores, an edit the scene refuses, an upload
rejected) say what was refused and why, in one line, and keep the scene as it was.

>>> from qhcore.scene import SceneError
>>> refusal(SceneError("<edit>: goal.k: Input should be greater than 0\\nmore"))
'goal.k: Input should be greater than 0'
>>> title(refusal(SceneError("<edit>: goal.k: Input should be greater than 0")))
'Refused'
>>> title(ignored("k_t (vortex)", "not a finite number: nan")), title(loaded("a.toml"))
('Refused', 'qh-sandbox')
"""

from __future__ import annotations

__all__ = ["SELECT_AN_OBJECT", "SELECT_AN_OBSTACLE", "could_not_draw", "error_line",
           "ignored", "internal_error", "lesson_step", "loaded", "no_shipped_scene",
           "refusal", "title", "upload_rejected"]

SOURCE = "<edit>: "
"""What qhcore puts before the key of an edit's error (the panel does not show it)."""
SELECT_AN_OBSTACLE = "Select an obstacle first."
SELECT_AN_OBJECT = "Select an object first (click it in the view or pick it in the list)."
_REFUSED = ("Ignored ", "Upload rejected")


def refusal(err: BaseException) -> str:
    """An edit the scene refused (:class:`~qhcore.scene.SceneError`, a ValueError): the
    first line of the error, which names the key."""
    text = str(err).splitlines()[0] if str(err) else type(err).__name__
    return text.removeprefix(SOURCE)


def ignored(label: str, why: str) -> str:
    """A value a page sent that the inbound gate did not let through."""
    return f"Ignored {label}: {why}."


def upload_rejected(why: str) -> str:
    return f"Upload rejected: {why}; the current scene is kept."


def loaded(name: str) -> str:
    return f"Loaded {name}."


def no_shipped_scene(name: str) -> str:
    return f"No shipped scene is called {name[:80]!r}."


def lesson_step(index: int, why: str) -> str:
    """A lesson step (``index`` from 0) that could not open its scene."""
    return f"Lesson step {index + 1}: {why}"


def error_line(exc: BaseException) -> str:
    """An exception as one line of at most 160 characters."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:160]


def could_not_draw(what: str) -> str:
    return f"Could not draw that scene ({what}); the last one is back. See the server log."


def internal_error(what: str) -> str:
    return f"Internal error while drawing ({what}); see the server log."


def title(text: str) -> str:
    """The notification's title: "Refused" for a refusal, else "qh-sandbox"."""
    first = text.split(" ", 1)[0]
    return "Refused" if text.startswith(_REFUSED) or first.endswith(":") else "qh-sandbox"
