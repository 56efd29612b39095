"""What a client may send: every websocket message is checked before viser applies it.

viser applies a client's message first and asks questions later: a GUI value is cast
with ``float()``/``int()`` (a string raises inside viser, a traceback in the log), set on
the handle and, in ``--shared`` mode, broadcast to every other tab before any callback
of ours runs; a gizmo's pose (NaN included) is stored and broadcast the same way; a
camera report with ``fov = 0`` or an image height of 0 reaches every layout computation.
:class:`InboundGate` sits in front (``AccessPolicy.gate``, called on each message's
bytes as the connection reads it) and lets through only messages a real page could send:

* ``GuiUpdateMessage`` to one of a sandbox's controls: only its ``value``, of the
  control's type (a finite number for sliders and number boxes, clamped to the control's
  range and rewritten so the clamped value is what viser applies and broadcasts; two
  finite numbers for a position; one of the offered options for a dropdown or a button
  group; a bool for a checkbox or button). Anything else is dropped and the sandbox says
  why in one line, as for any refused input;
* ``ViewerCameraMessage``: finite pose, 0 < fov < pi, 0 < near < far, image sizes from 1
  to :data:`MAX_IMAGE_PX`;
* ``TransformControlsUpdateMessage`` (a gizmo drag): finite position within
  :data:`~qhcore.scene.MAX_MAGNITUDE`, finite non-zero orientation;
* ``ScenePointerMessage`` (a click on the surface): finite ray.

Messages the gate cannot decode pass on unchanged (viser refuses them itself; the fuzz
tests cover that), and so do message types it does not know.

The gate is the only check of a control's value: the panel's callbacks take what it lets
through. A control's type, range and options are its handle's, made from its one
declaration (:mod:`app.sandbox.controls`; ranges that scale with the scene are written
onto the handle by :func:`app.sandbox.panel.sync_panel`). Uploads are limited beside it
(:mod:`app.sandbox.uploads`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import msgspec
import viser

from app.sandbox import viser_compat as compat
from app.sandbox.messages import ignored
from qhcore.scene import MAX_MAGNITUDE

__all__ = ["MAX_IMAGE_PX", "InboundGate"]

log = logging.getLogger("qh_sandbox.inbound")

MAX_IMAGE_PX = 16384
"""Largest image width or height a camera report may give (an 8K screen is 7680)."""
MAX_TEXT = 10_000
"""Longest string a text value may carry (a dropdown's value is an option: far less)."""


@dataclass(frozen=True)
class _Control:
    handle: Any
    refuse: Callable[[str], None]
    """Tells the control's sandbox (one line)."""


def _number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) \
        and abs(v) <= MAX_MAGNITUDE


def _numbers(v: object, n: int) -> bool:
    return isinstance(v, list | tuple) and len(v) == n and all(_number(x) for x in v)


class InboundGate:
    """Checks (and where needed rewrites) each incoming message; see the module docstring.

    Call it with a message's bytes: it returns the bytes to hand to viser (the same or a
    rewritten message) or None to drop the message."""

    def __init__(self) -> None:
        self._controls: dict[str, _Control] = {}
        self._lock = threading.Lock()
        self._last_log: dict[str, float] = {}
        self.dropped = 0
        """Messages dropped so far (tests and the log read it)."""

    def register(self, handles: Iterable[Any], refuse: Callable[[str], None]) -> None:
        """Accept values for these GUI handles; ``refuse(text)`` reports a refusal."""
        with self._lock:
            for h in handles:
                self._controls[compat.element_id(h)] = _Control(h, refuse)

    def forget(self, handles: Iterable[Any]) -> None:
        with self._lock:
            for h in handles:
                self._controls.pop(compat.element_id(h), None)

    def __call__(self, raw: Any) -> Any:
        if not isinstance(raw, bytes | bytearray):
            return raw
        try:
            msg = msgspec.msgpack.decode(raw)
        except msgspec.DecodeError:
            return raw
        if not isinstance(msg, dict):
            return raw
        kind = msg.get("type")
        if kind == "GuiUpdateMessage":
            return self._gui(raw, msg)
        check = _CHECKS.get(str(kind))
        if check is None:
            return raw
        reason = check(msg)
        if reason is None:
            return raw
        self._drop(str(kind), reason)
        return None

    def _drop(self, kind: str, reason: str) -> None:
        self.dropped += 1
        now = time.monotonic()
        if now - self._last_log.get(kind, -math.inf) > 1.0:  # a flood logs once a second
            self._last_log[kind] = now
            log.warning("qh-sandbox: dropped a %s: %s", kind, reason)

    def _gui(self, raw: Any, msg: dict[str, Any]) -> Any:
        with self._lock:
            ctl = self._controls.get(str(msg.get("uuid")))
        if ctl is None:
            return raw  # not one of ours (viser ignores unknown controls)
        h = ctl.handle
        label = str(getattr(h, "label", "a control"))
        updates = msg.get("updates")
        if not isinstance(updates, dict) or set(updates) != {"value"}:
            return self._refuse(ctl, label, "only its value can be set")
        value = updates["value"]
        shown = repr(value)[:60]
        if isinstance(h, viser.GuiSliderHandle | viser.GuiNumberHandle):
            if not _number(value):
                return self._refuse(ctl, label, f"not a finite number: {shown}")
            lo = -math.inf if h.min is None else float(h.min)
            hi = math.inf if h.max is None else float(h.max)
            clamped = min(max(value, lo), hi)
            if isinstance(h.value, int) and not isinstance(h.value, bool):
                clamped = round(clamped)
            if clamped != value:
                updates["value"] = clamped
                compat.send_value(h, clamped)  # (see _refuse)
                return msgspec.msgpack.encode(msg)
            return raw
        if isinstance(h, viser.GuiVector2Handle | viser.GuiVector3Handle):
            if not _numbers(value, len(h.value)):
                return self._refuse(ctl, label, f"not {len(h.value)} finite numbers: {shown}")
            return raw
        if isinstance(h, viser.GuiDropdownHandle | viser.GuiButtonGroupHandle):
            if not isinstance(value, str) or value not in h.options:
                return self._refuse(ctl, label, f"{shown} is not one of its options")
            return raw
        if isinstance(h, viser.GuiCheckboxHandle | viser.GuiButtonHandle):
            if not isinstance(value, bool):
                return self._refuse(ctl, label, f"not true or false: {shown}")
            return raw
        if isinstance(h, viser.GuiUploadButtonHandle):
            return self._refuse(ctl, label, "files come as an upload, not as a value")
        if isinstance(value, str) and len(value) <= MAX_TEXT:
            return raw
        return self._refuse(ctl, label, f"not a text of at most {MAX_TEXT} characters")

    def _refuse(self, ctl: _Control, label: str, why: str) -> None:
        self._drop("GuiUpdateMessage", f"{label}: {why}")
        ctl.refuse(ignored(label, why))
        if not isinstance(ctl.handle, viser.GuiButtonHandle | viser.GuiUploadButtonHandle):
            # the sender's page shows what was typed (viser echoes nothing back to it, and
            # its setter skips a value the handle already holds): tell it what holds
            compat.send_value(ctl.handle, ctl.handle.value)
        return None


def _camera(msg: dict[str, Any]) -> str | None:
    for key, n in (("wxyz", 4), ("position", 3), ("look_at", 3), ("up_direction", 3)):
        if not _numbers(msg.get(key), n):
            return f"{key} is not {n} finite numbers"
    fov, near, far = msg.get("fov"), msg.get("near"), msg.get("far")
    if not (_number(fov) and 0 < fov < math.pi):  # type: ignore[operator]
        return f"fov {fov!r} is not between 0 and pi"
    if not (_number(near) and _number(far) and 0 < near < far):  # type: ignore[operator]
        return "near and far are not 0 < near < far"
    for key in ("image_width", "image_height"):
        v = msg.get(key)
        if not (isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_IMAGE_PX):
            return f"{key} {v!r} is not a size from 1 to {MAX_IMAGE_PX}"
    if not any(msg["up_direction"]):
        return "up_direction is zero"
    return None


def _gizmo(msg: dict[str, Any]) -> str | None:
    if not _numbers(msg.get("position"), 3):
        return "position is not 3 finite numbers"
    q = msg.get("wxyz")
    if not _numbers(q, 4) or not any(q):  # type: ignore[arg-type]
        return "wxyz is not a finite non-zero quaternion"
    return None


def _pointer(msg: dict[str, Any]) -> str | None:
    for key in ("ray_origin", "ray_direction"):
        v = msg.get(key)
        if v is not None and not _numbers(v, 3):
            return f"{key} is not 3 finite numbers"
    return None


_CHECKS: dict[str, Callable[[dict[str, Any]], str | None]] = {
    "ViewerCameraMessage": _camera,
    "TransformControlsUpdateMessage": _gizmo,
    "ScenePointerMessage": _pointer,
}
