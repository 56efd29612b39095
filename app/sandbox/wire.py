"""A headless client speaking viser's wire protocol: the tests' and benchmarks' browser tab.

It sends what a page sends (the camera report that makes it a connected client, GUI
updates, gizmo drags, raw or malformed messages) and decodes what the server sends:
frames of ``[8-byte size][8-byte zstd size][zstd msgpack][binary buffers]``. GUI elements
are remembered by label (``gui_uuid("k_t (vortex)")``) from their creation messages.

>>> decode_frame(encode_frame_for_tests([{"type": "X", "a": 1}]))
[{'type': 'X', 'a': 1}]
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import urlsplit

import msgspec.msgpack
import viser
import zstandard
from websockets.sync.client import ClientConnection, connect

__all__ = ["SURFACE_NODE", "WireClient", "decode_frame", "encode_frame_for_tests", "has_surface"]

SURFACE_NODE = "/field/surface"

Message = dict[str, Any]


def decode_frame(frame: bytes) -> list[Message]:
    """The messages of one server frame (binary buffers left out)."""
    n = int.from_bytes(frame[0:8], "little")
    z = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + z], max_output_size=n)
    return list(msgspec.msgpack.decode(inner)["messages"])


def encode_frame_for_tests(messages: list[Message]) -> bytes:
    """A server-style frame of ``messages`` (no binary buffers), for doctests."""
    inner = msgspec.msgpack.encode({"messages": messages, "timestampSec": 0.0,
                                    "binaryBufferLengths": ()})
    z = zstandard.ZstdCompressor(level=1).compress(inner)
    return len(inner).to_bytes(8, "little") + len(z).to_bytes(8, "little") + z


class WireClient:
    """One websocket connection to a sandbox server, as a browser tab would hold it."""

    def __init__(self, url: str, *, origin: str | None = None, timeout: float = 30.0,
                 host_header: str | None = None,
                 extra_headers: dict[str, str] | None = None) -> None:
        """``host_header`` connects to ``url``'s address but names another host, as a page
        reached by DNS rebinding would (``rebind.example:8080`` resolving to 127.0.0.1)."""
        ws_url = url.replace("http://", "ws://", 1)
        sock = None
        if host_header is not None:
            parts = urlsplit(ws_url)
            sock = socket.create_connection((parts.hostname, parts.port), timeout=timeout)
            ws_url = f"ws://{host_header}/"
        self.ws: ClientConnection = connect(
            ws_url, subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None, compression=None, open_timeout=timeout, sock=sock,
            origin=origin, additional_headers=dict(extra_headers or {}))  # type: ignore[arg-type]
        self.gui: dict[str, Message] = {}
        """GUI creation messages by label."""
        self.nodes: dict[str, Message] = {}
        """Scene node creation messages by name (the last one of each)."""

    def send(self, msg_type: str, **fields: Any) -> None:
        self.ws.send(msgspec.msgpack.encode({"type": msg_type, **fields}))

    def send_raw(self, data: bytes) -> None:
        self.ws.send(data)

    def hello(self, width: int = 880, height: int = 540) -> None:
        """The camera report a page sends first: the server then counts it as a client."""
        self.send("ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, -3.0, 3.0),
                  fov=1.3, near=0.01, far=1000.0, image_height=height, image_width=width,
                  look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))

    def _note(self, msgs: Iterable[Message]) -> None:
        for m in msgs:
            props = m.get("props")
            if m.get("type", "").startswith("Gui") and isinstance(props, dict) and \
                    "label" in props and "uuid" in m:
                self.gui[str(props["label"])] = m
            elif "name" in m and m.get("type", "").endswith("Message") and "props" in m:
                self.nodes[str(m["name"])] = m

    def recv(self, timeout: float = 30.0) -> list[Message]:
        """The messages of the next frame (raises TimeoutError)."""
        frame = self.ws.recv(timeout=timeout)
        assert isinstance(frame, bytes)
        msgs = decode_frame(frame)
        self._note(msgs)
        return msgs

    def until(self, cond: Callable[[list[Message]], bool], timeout: float = 60.0
              ) -> list[Message]:
        """Read frames until one satisfies ``cond``; returns that frame's messages."""
        t_end = time.monotonic() + timeout
        while True:
            left = t_end - time.monotonic()
            if left <= 0:
                raise TimeoutError("no frame satisfied the condition")
            msgs = self.recv(timeout=left)
            if cond(msgs):
                return msgs

    def drain(self, quiet: float = 0.3) -> int:
        """Read until the server has been quiet for ``quiet`` s; returns frames read."""
        n = 0
        while True:
            try:
                self.recv(timeout=quiet)
            except TimeoutError:
                return n
            n += 1

    def gui_uuid(self, label: str) -> str:
        return str(self.gui[label]["uuid"])

    def set_gui(self, label: str, value: Any) -> None:
        """What the page sends when the user changes a control (or clicks a button)."""
        self.send("GuiUpdateMessage", uuid=self.gui_uuid(label), updates={"value": value})

    def click(self, name: str) -> None:
        """Click a button by its label, or one of a button group's buttons by its name."""
        if name in self.gui:
            self.set_gui(name, True)
            return
        for msg in self.gui.values():
            if msg.get("type") == "GuiButtonGroupMessage" and \
                    name in msg.get("props", {}).get("options", ()):
                self.send("GuiUpdateMessage", uuid=str(msg["uuid"]), updates={"value": name})
                return
        raise KeyError(name)

    def close(self) -> None:
        self.ws.close()


def has_surface(msgs: list[Message]) -> bool:
    """True when a frame carries a new field surface."""
    return any(m.get("type") == "GlbMessage" and m.get("name") == SURFACE_NODE for m in msgs)
