"""app.sandbox.viser_compat: every shim finds the private name it uses in the installed
viser (an upgrade that moves one fails here, by name, before the sandbox breaks)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import viser
from websockets.exceptions import ConnectionClosed

from app.sandbox import viser_compat as compat
from app.sandbox.wire import WireClient
from tests.waiting import wait_for


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_written_for_this_viser() -> None:
    assert viser.__version__.split(".")[:2] == compat.VISER_VERSION.split(".")[:2]


def test_scene_nodes_and_gui_ids(server: viser.ViserServer) -> None:
    frame = server.scene.add_frame("/compat", show_axes=False)
    server.scene.add_icosphere("/compat/dot", radius=0.1)
    assert {"/compat", "/compat/dot"} <= compat.node_names(server.scene)
    assert compat.node(server.scene, "/compat") is frame and not compat.is_removed(frame)
    frame.remove()
    assert compat.is_removed(frame) and "/compat/dot" not in compat.node_names(server.scene)
    slider = server.gui.add_slider("compat", 0.0, 1.0, 0.1, 0.5)
    other = server.gui.add_slider("compat 2", 0.0, 1.0, 0.1, 0.5)
    assert compat.element_id(slider) != compat.element_id(other)
    compat.send_value(slider, 0.5)  # queued for every page (none here)
    assert compat.unfinished_uploads(server.gui) == {}


def test_message_hooks(server: viser.ViserServer) -> None:
    seen: list[object] = []
    undo = compat.on_upload_start(server.gui, lambda _cid, msg: seen.append(msg))
    undo()
    undo = compat.on_upload_part(server.gui, lambda _cid, msg: seen.append(msg))
    undo()
    compat.replace_share_handlers(server, lambda _cid, msg: seen.append(msg))


def test_connections_are_seen_first_and_aborted_at_once() -> None:
    received: list[bytes] = []

    def spy(recv: Any) -> Any:
        async def recv_and_note(*args: Any, **kwargs: Any) -> Any:
            raw = await recv(*args, **kwargs)
            received.append(raw)
            return raw
        return recv_and_note

    def wrap(process_request: Any) -> Any:
        def check(connection: Any, request: Any) -> Any:
            compat.wrap_receive(connection, spy)
            return None if process_request is None else process_request(connection, request)
        return check

    with compat.websockets_serve_hook(wrap) as served:
        srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        assert served, "viser no longer builds its server with websockets' serve()"
        c = WireClient(f"http://127.0.0.1:{srv.get_port()}")
        c.hello()
        wait_for(lambda: received and srv.get_clients(), what="the camera report, seen first")
        compat.abort_connections(srv)
        with pytest.raises(ConnectionClosed):  # (not a TimeoutError: it is gone at once)
            while True:
                c.recv(timeout=5)
    finally:
        srv.stop()


def test_the_client_page_is_where_the_sandbox_reads_it() -> None:
    page = compat.client_index_path().read_bytes()
    assert b"<head>" in page and b"<script" in page
