"""Uploads, beside the inbound gate: how big, how many at once, how long, and how a file
becomes a scene.

viser buffers every part of an upload in memory until the last one arrives, and keeps an
unfinished transfer until its tab disconnects. :func:`limit_uploads` refuses one over
:data:`MAX_UPLOAD_BYTES` as soon as it announces itself, holds at most one unfinished
upload per tab and drops one not finished within :data:`UPLOAD_TIMEOUT_S`.
:func:`load_upload` reads a finished one (``.toml`` or ``.json``, never evaluated).
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import viser

from app.sandbox import viser_compat as compat
from app.sandbox.messages import upload_rejected
from app.sandbox.state import SandboxState
from qhcore.scene import MAX_FILE_BYTES, Scene, SceneError, parse_scene_text

__all__ = ["MAX_SHOWN_NAME", "MAX_UPLOAD_BYTES", "UPLOAD_PART_BYTES", "UPLOAD_TIMEOUT_S",
           "limit_uploads", "load_upload", "shown_name"]

MAX_UPLOAD_BYTES = MAX_FILE_BYTES
"""Largest scene file an upload may carry (1 MiB, the scene files' limit); larger ones are
refused unread."""
UPLOAD_PART_BYTES = 512 * 1024
"""viser's client sends a file in parts of this size."""
UPLOAD_TIMEOUT_S = 60.0
"""An upload not finished this long after it started is dropped (1 MiB in 60 s: 17 kB/s)."""
MAX_SHOWN_NAME = 120
"""Longest file name a message shows (a browser may send a 5,000-character name)."""


def shown_name(name: str) -> str:
    """An uploaded file's name as messages show it: control characters escaped, at most
    :data:`MAX_SHOWN_NAME` characters (the middle elided: the suffix stays visible).

    >>> shown_name("a" * 200 + ".toml")[-12:], len(shown_name("a" * 200 + ".toml"))
    ('aaaaaaa.toml', 120)
    """
    if not name.isprintable():
        name = name.encode("unicode_escape").decode("ascii")
    if len(name) <= MAX_SHOWN_NAME:
        return name
    keep = (MAX_SHOWN_NAME - 3) // 2
    return name[:keep] + "..." + name[-(MAX_SHOWN_NAME - 3 - keep):]


def load_upload(name: str, content: bytes) -> Scene:
    """The scene in an uploaded file (what *Upload scene* does with it): ``.toml`` or
    ``.json`` only, at most :data:`MAX_UPLOAD_BYTES`, parsed without touching the disk and
    never evaluated (tomllib / json). Raises :class:`SceneError` in one line.

    >>> load_upload("a.txt", b"")
    Traceback (most recent call last):
    ...
    qhcore.scene.SceneError: a.txt: <file>: expected a .toml or .json scene file
    """
    suffix = Path(name[-16:]).suffix.lower()  # (the name is the client's: any length)
    name = shown_name(name)
    if suffix not in (".toml", ".json"):
        raise SceneError(f"{name}: <file>: expected a .toml or .json scene file")
    if len(content) > MAX_UPLOAD_BYTES:
        raise SceneError(f"{name}: <file>: {len(content) / 1e6:.1f} MB is over the "
                         f"{MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files")
    return parse_scene_text(content, "toml" if suffix == ".toml" else "json", name)


def limit_uploads(gui: viser.GuiApi, upload: viser.GuiUploadButtonHandle,
                  state: SandboxState) -> None:
    """Refuse an upload over :data:`MAX_UPLOAD_BYTES` as soon as it announces itself, and
    hold at most one unfinished upload per tab, for at most :data:`UPLOAD_TIMEOUT_S`.

    The handlers run right after viser's own, on its event loop: a refused transfer is
    dropped from viser's buffer (later parts of an unknown transfer are discarded as they
    arrive), the client is told the transfer is over (its progress bar closes) and the
    panel says why. The scene is kept.

    One tab starting transfers it never finished held 367 MiB. So a tab's new upload
    replaces its unfinished one (a page sends one file at a time), a transfer whose parts
    come to more than it announced is dropped, and one not finished in time too.
    """
    uuid = compat.element_id(upload)
    max_parts = -(-MAX_UPLOAD_BYTES // UPLOAD_PART_BYTES)
    uploads = compat.unfinished_uploads(gui)
    timers: dict[str, asyncio.TimerHandle] = {}

    def drop(transfer: str, total: int, why: str) -> None:
        timer = timers.pop(transfer, None)
        if timer is not None:
            timer.cancel()
        if uploads.pop(transfer, None) is None:
            return
        compat.end_upload(gui, uuid, transfer, total)
        state.set_message(upload_rejected(why))

    def on_start(client_id: int, msg: compat.FileTransferStartUpload) -> None:
        if msg.source_component_uuid != uuid:
            return
        name = shown_name(Path(msg.filename).name or "upload")
        if not (0 <= msg.size_bytes <= MAX_UPLOAD_BYTES and 0 <= msg.part_count <= max_parts):
            drop(msg.transfer_uuid, msg.size_bytes,
                 f"{name}: {msg.size_bytes / 1e6:.1f} MB is over the "
                 f"{MAX_UPLOAD_BYTES / 1e6:.1f} MB limit for scene files")
            return
        for transfer, st in list(uploads.items()):  # this tab's earlier, unfinished one
            if transfer != msg.transfer_uuid and st.get("client_id") == client_id:
                uploads.pop(transfer, None)
        for transfer in [k for k in timers if k not in uploads]:  # finished or replaced
            timers.pop(transfer).cancel()
        timers[msg.transfer_uuid] = asyncio.get_running_loop().call_later(  # (handlers run
            UPLOAD_TIMEOUT_S, drop, msg.transfer_uuid, msg.size_bytes,  # on the event loop)
            f"{name} was not finished within {UPLOAD_TIMEOUT_S:.0f} s")

    def on_part(_client_id: int, msg: compat.FileTransferPart) -> None:
        st = uploads.get(msg.transfer_uuid)
        if st is not None and st["transferred_bytes"] > st["total_bytes"]:
            name = shown_name(Path(st["filename"]).name or "upload")
            drop(msg.transfer_uuid, st["total_bytes"], f"{name}: more bytes than it announced")

    compat.on_upload_start(gui, on_start)
    compat.on_upload_part(gui, on_part)
