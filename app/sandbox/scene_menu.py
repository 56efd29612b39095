"""The *Scene* dropdown's entries: the shipped scenes by title (in lesson order), the scene
the server was started with, and this sandbox's last upload.

A client chooses an entry, never a path: only shipped scenes are read, by their stem
(:func:`qhcore.scene.load_static_scene`); the start scene and the upload are kept as they
were loaded, so choosing them again reads no file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path

from app.sandbox.messages import no_shipped_scene
from qhcore.scene import (
    Scene,
    SceneError,
    load_scene,
    load_static_scene,
    scenes_in_lesson_order,
    shipped_dir,
)

__all__ = ["UPLOAD_PREFIX", "SceneMenu", "scene_options", "scene_titles"]

UPLOAD_PREFIX = "upload: "
"""The scene dropdown's entry for an uploaded scene (choosing a static one again works)."""


def scene_options() -> dict[str, Traversable]:
    """Shipped scene stem -> its file, in lesson order."""
    return {Path(p.name).stem: p for p in scenes_in_lesson_order()}


_TITLES: dict[tuple[tuple[str, int, int], ...], dict[str, str]] = {}


def scene_titles() -> dict[str, str]:
    """Dropdown entry (the scene's title) -> static scene stem, in lesson order.

    Read again only when a file in ``static_scenes/`` changes: the loop syncs the panel
    after every edit, and parsing every shipped scene each time was a fifth of the server's
    time while one tab sent a flood of slider moves."""
    folder = shipped_dir()
    try:
        # (installed from a wheel the files never change; in a checkout they may)
        key = tuple(sorted((p.name, st.st_mtime_ns, st.st_size)
                           for p in folder.iterdir() for st in (p.stat(),))) \
            if isinstance(folder, Path) else (("package", 0, 0),)
    except OSError:
        key = ()
    cached = _TITLES.get(key)
    if cached is not None:
        return dict(cached)
    out: dict[str, str] = {}
    for stem, path in scene_options().items():
        try:
            out[load_scene(path, f"static_scenes/{path.name}").name] = stem
        except SceneError:
            out[stem] = stem
    _TITLES.clear()
    _TITLES[key] = out
    return dict(out)


def entry_for(scene_key: str) -> str:
    """The dropdown entry that shows ``scene_key`` (a stem's title, else the key)."""
    return next((t for t, stem in scene_titles().items() if stem == scene_key), scene_key)


def entries_with(options: tuple[str, ...], entry: str) -> tuple[str, ...]:
    """The dropdown's entries with ``entry`` among them: an uploaded scene is listed
    first, in place of an earlier upload."""
    if entry in options:
        return options
    return (entry, *(o for o in options if not o.startswith(UPLOAD_PREFIX)))


@dataclass
class SceneMenu:
    """One sandbox's dropdown: what each entry loads."""

    start_key: str = ""
    """What the dropdown shows when the panel is made (a stem, or the scene's name)."""
    start: dict[str, Scene] = field(default_factory=dict)
    """The scene the server was started with (``--scene PATH``), by its entry."""
    uploaded: dict[str, Scene] = field(default_factory=dict)
    """The last uploaded scene by its entry (``upload: <name>``)."""

    @classmethod
    def for_start(cls, scene_key: str, scene: Scene) -> SceneMenu:
        entry = entry_for(scene_key)
        return cls(scene_key, start={} if entry in scene_titles() else {entry: scene})

    def initial_entries(self) -> tuple[tuple[str, ...], str]:
        """The entries a new panel lists, and the one it shows."""
        current = entry_for(self.start_key)
        titles = tuple(scene_titles())
        return (titles if current in titles else (current, *titles)), current

    def remember_upload(self, entry: str, scene: Scene) -> None:
        self.uploaded.clear()
        self.uploaded[entry] = scene

    def choose(self, entry: str) -> tuple[Scene, str]:
        """The scene an entry loads and the key the dropdown then shows; SceneError (one
        line) for an entry that is no shipped scene or a shipped scene that is broken."""
        for kept in (self.uploaded, self.start):
            if entry in kept:
                return kept[entry], entry
        stem = scene_titles().get(entry)
        if stem is None:  # only shipped scenes by their titles: never a path from a client
            raise SceneError(no_shipped_scene(entry))
        return load_static_scene(stem), stem
