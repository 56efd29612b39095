"""Where a result came from: the software, its version, the command and its arguments, and
what identifies the input (the scene's or the study's SHA-256).

Every ``--json`` document of every subcommand carries it under ``"provenance"``; ``sweep``
also writes it into its Parquet table's metadata (key :data:`PARQUET_KEY`) and its summary
JSON. ``qh-sandbox --version`` prints :func:`version_text`.

A scene is identified by :func:`scene_sha256`: the SHA-256 of the scene as loaded (every key,
defaults filled in), not of the file's bytes, so a scene's ``.toml`` and the ``.json`` the
sandbox downloads hash the same, and comments do not count. A study by its plan's hash
(:func:`qhcore.study.study_hash`: what determines its table, the base scene included).
"""

from __future__ import annotations

import argparse
import hashlib
import json
from typing import Any

from qhcore import __version__
from qhcore.scene import Scene, scene_to_dict

SOFTWARE = "qh-sandbox"
PARQUET_KEY = b"qh-sandbox"
"""The key of the provenance (JSON) in a sweep table's Parquet schema metadata."""


def version_text() -> str:
    """What ``qh-sandbox --version`` prints, e.g. ``qh-sandbox 0.2.0``."""
    return f"{SOFTWARE} {__version__}"


def scene_sha256(scene: Scene) -> str:
    """SHA-256 (hex) of the scene's canonical JSON: :func:`qhcore.scene.scene_to_dict`,
    keys sorted, no spaces.

    >>> from qhcore.scene import parse_scene
    >>> a = parse_scene({"name": "a", "bounds": [[-1, -1], [1, 1]], "field": {"k_t": 0}})
    >>> b = parse_scene({"bounds": [[-1, -1], [1, 1]], "name": "a", "field": {"k_t": 0.0}})
    >>> scene_sha256(a) == scene_sha256(b), len(scene_sha256(a))
    (True, 64)
    """
    text = json.dumps(scene_to_dict(scene), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _arguments(args: argparse.Namespace) -> dict[str, Any]:
    """The parsed command-line arguments (JSON values), without the subcommand's name."""
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in sorted(vars(args).items()) if k != "command"}


def provenance(command: str, args: argparse.Namespace, **inputs: Any) -> dict[str, Any]:
    """``{"software", "version", "command", "arguments", **inputs}`` for ``command`` run with
    the parsed ``args``; ``inputs`` name what it read (``scene=...`` or ``study=...``)."""
    return {"software": SOFTWARE, "version": __version__, "command": command,
            "arguments": _arguments(args), **inputs}


def scene_provenance(command: str, args: argparse.Namespace, scene: Scene) -> dict[str, Any]:
    """:func:`provenance` of a command that read ``scene`` from ``args.scene`` (the name or
    path as given)."""
    return provenance(command, args, scene={"source": args.scene, "name": scene.name,
                                            "sha256": scene_sha256(scene)})


def study_provenance(args: argparse.Namespace, name: str, source: str,
                     study_hash: str) -> dict[str, Any]:
    """:func:`provenance` of ``sweep``: the study's name, its source and its hash."""
    return provenance("sweep", args, study={"source": source, "name": name,
                                            "sha256": study_hash})


def parquet_metadata(prov: dict[str, Any]) -> dict[bytes, bytes]:
    """The Parquet schema metadata that carries ``prov`` (read it back with
    ``json.loads(pyarrow.parquet.read_schema(path).metadata[PARQUET_KEY])``)."""
    return {PARQUET_KEY: json.dumps(prov, sort_keys=True).encode()}
