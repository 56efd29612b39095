"""Every use of viser's private API, in one place: an upgrade of viser touches this file.

Written for viser 1.1.1 (``viser.__version__``; pyproject pins ``viser>=1.1,<1.2``). viser
has no public API for what these shims do; each says which private name it uses and why
the sandbox needs it. After an upgrade, read viser's ``_viser.py``, ``_gui_api.py``,
``_scene_api.py`` and ``infra/_infra.py`` for these names and run the suite (the security,
inbound and upload tests fail when a shim stops working).

- :func:`is_removed`: a scene node handle's ``_impl.removed`` (a removed node must not be
  touched again; viser raises on a removed handle's setters).
- :func:`element_id`: a GUI handle's ``_impl.uuid``, the id its websocket messages carry
  (the inbound gate keys controls by it; tests find the page element by it).
- :func:`node_names`: a scene API's ``_handle_from_node_name`` (the nodes it has now).
- :func:`send_value`: a ``GuiUpdateMessage`` queued on the handle's GUI API's
  ``_websock_interface`` (the sender's page is told the value that holds; viser's setter
  skips a value the handle already has and echoes nothing to the sender).
- :func:`unfinished_uploads`, :func:`end_upload`, :func:`on_upload_start`,
  :func:`on_upload_part`: a GUI API's ``_current_file_upload_states`` and the
  ``FileTransfer*`` messages of ``viser._messages`` (uploads are refused or dropped while
  they arrive, before viser has buffered them whole).
- :func:`send_initial_camera`: ``client._websock_connection`` and the ``SetCamera*``
  messages with ``initial=True`` (what viser's *Reset View* returns to, per client).
- :func:`replace_share_handlers`: the server's ``_websock_server`` handlers for
  ``ShareUrlRequest`` / ``ShareUrlDisconnect`` (no client message opens the share tunnel).
- :func:`abort_connections`: the server's ``_websock_server._background_event_loop`` and
  ``_live_connections`` (a stopping server drops its tabs at once).
- :func:`websockets_serve_hook`: viser builds its websockets server inside its
  constructor with ``websockets.asyncio.server.serve`` and no ``process_request`` hook;
  the hook wraps that function while the constructor runs.
- :func:`client_index_path`: where viser's built client page is inside its package (the
  sandbox serves its own version of that page, :mod:`app.sandbox.page`).
- :func:`wrap_receive`: viser reads every client message with ``await connection.recv()``
  (``infra._infra._message_consumer``); wrapping ``recv`` is where the server sees a
  message before viser does.

Threading in viser 1.1 (what the callbacks here and in the sandbox rely on): a plain
``def`` callback (GUI ``on_update``/``on_click``/``on_upload``, scene node ``on_click``
and ``on_update``, camera ``on_update``, client connect/disconnect) runs on the server's
thread pool (a ``ThreadPoolExecutor`` of 32 threads); an ``async def`` one is awaited on
viser's event loop, in message order. Handlers given to :func:`on_upload_start` and
:func:`on_upload_part` (``register_handler``) run on the event loop too. Assigning a
handle's ``value`` in Python runs its callbacks at once on the assigning thread, with
``event.client`` None.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import viser
from viser import _messages

__all__ = [
    "VISER_VERSION",
    "FileTransferPart",
    "FileTransferStartUpload",
    "abort_connections",
    "client_index_path",
    "element_id",
    "end_upload",
    "is_removed",
    "node_names",
    "on_upload_part",
    "on_upload_start",
    "replace_share_handlers",
    "send_initial_camera",
    "send_value",
    "unfinished_uploads",
    "websockets_serve_hook",
    "wrap_receive",
]

VISER_VERSION = "1.1.1"
"""The viser these shims were written for and tested with."""

FileTransferStartUpload = _messages.FileTransferStartUpload
"""A page's announcement of an upload: ``source_component_uuid``, ``transfer_uuid``,
``filename``, ``size_bytes``, ``part_count``."""
FileTransferPart = _messages.FileTransferPart
"""One part of an upload: ``transfer_uuid`` (and the bytes)."""


def is_removed(handle: Any) -> bool:
    """True when a scene node handle's node was removed (``handle._impl.removed``)."""
    return bool(handle._impl.removed)


def element_id(handle: Any) -> str:
    """The id a GUI handle's messages carry (``handle._impl.uuid``); None-safe callers
    use :func:`getattr` on handles that may not be viser's."""
    return str(handle._impl.uuid)


def node_names(scene: viser.SceneApi) -> set[str]:
    """The names of the nodes a scene API has now (removed ones are gone)."""
    return set(scene._handle_from_node_name)


def node(scene: viser.SceneApi, name: str) -> Any:
    """The handle of the node called ``name`` (KeyError if there is none)."""
    return scene._handle_from_node_name[name]


def send_value(handle: Any, value: object) -> None:
    """Send a control's value to every page that shows it (the sender's included)."""
    impl = handle._impl
    impl.gui_api._websock_interface.queue_message(
        _messages.GuiUpdateMessage(impl.uuid, {"value": value}))


def unfinished_uploads(gui: viser.GuiApi) -> dict[str, Any]:
    """viser's buffer of uploads in progress, by transfer id: each a dict with
    ``client_id``, ``filename``, ``transferred_bytes``, ``total_bytes`` (and the parts).
    Popping an entry makes viser discard the transfer's later parts."""
    return gui._current_file_upload_states


def end_upload(gui: viser.GuiApi, component_id: str, transfer: str, total: int) -> None:
    """Tell the pages that a transfer is over (their progress bar closes)."""
    gui._websock_interface.queue_message(_messages.FileTransferPartAck(
        source_component_uuid=component_id, transfer_uuid=transfer,
        transferred_bytes=max(total, 0), total_bytes=max(total, 0)))


def on_upload_start(gui: viser.GuiApi,
                    handler: Callable[[int, _messages.FileTransferStartUpload], None]
                    ) -> Callable[[], None]:
    """Call ``handler(client_id, message)`` for every upload a page announces, after the
    handlers registered before (viser's own first), on the event loop. Returns what
    removes it again."""
    ws = gui._websock_interface
    ws.register_handler(_messages.FileTransferStartUpload, handler)
    return lambda: ws.unregister_handler(_messages.FileTransferStartUpload, handler)


def on_upload_part(gui: viser.GuiApi,
                   handler: Callable[[int, _messages.FileTransferPart], None]
                   ) -> Callable[[], None]:
    """Call ``handler(client_id, message)`` for every part of an upload, after the
    handlers registered before. Returns what removes it again."""
    ws = gui._websock_interface
    ws.register_handler(_messages.FileTransferPart, handler)
    return lambda: ws.unregister_handler(_messages.FileTransferPart, handler)


def send_initial_camera(client: viser.ClientHandle, position: tuple[float, float, float],
                        look_at: tuple[float, float, float],
                        up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
    """What viser's *Reset View* returns to, for this client only: the initial-camera
    messages its ``initial_camera`` broadcasts, sent to one connection. They are the same
    message types as a camera move, and viser's send buffer keeps only the newest of a
    type per send window: send them in a window of their own."""
    conn = client._websock_connection
    conn.queue_message(_messages.SetCameraLookAtMessage(look_at=look_at, initial=True))
    conn.queue_message(_messages.SetCameraPositionMessage(position=position, initial=True))
    conn.queue_message(_messages.SetCameraUpDirectionMessage(position=up, initial=True))


def replace_share_handlers(server: viser.ViserServer,
                           on_request: Callable[[int, object], None]) -> None:
    """Remove viser's handlers of ``ShareUrlRequest`` and ``ShareUrlDisconnect`` (they
    open and close the share tunnel) and call ``on_request(client_id, message)`` for a
    ``ShareUrlRequest`` instead."""
    ws = server._websock_server
    for message_cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        if message_cls in ws._incoming_handlers:
            ws.unregister_handler(message_cls)
    ws.register_handler(_messages.ShareUrlRequest, on_request)


def abort_connections(server: viser.ViserServer, timeout_s: float = 0.5) -> None:
    """Abort every client's connection at once, on viser's event loop (waits up to
    ``timeout_s``). viser's own stop closes them politely and waits up to 6 s for a tab
    that is not reading."""
    ws = server._websock_server
    loop = ws._background_event_loop
    if loop is None or loop.is_closed():
        return
    done = threading.Event()

    def abort_all() -> None:
        for conn in list(ws._live_connections.values()):
            transport = getattr(conn, "transport", None)
            if transport is not None:
                transport.abort()
        done.set()

    try:
        loop.call_soon_threadsafe(abort_all)
    except RuntimeError:  # the loop has just stopped
        return
    done.wait(timeout_s)


_SERVE_PATCH = threading.Lock()
"""Serialises :func:`websockets_serve_hook`: the patch is process-wide while it lasts."""


@contextmanager
def websockets_serve_hook(wrap: Callable[[Any], Any]) -> Iterator[list[Any]]:
    """While the context lasts, every websockets server is created with
    ``process_request=wrap(the process_request it was given)``; yields the list of the
    servers created (``websockets.asyncio.server.serve`` objects). Create the
    :class:`viser.ViserServer` inside it."""
    import websockets.asyncio.server as wss

    original = wss.serve
    served: list[Any] = []

    def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        made = original(*args, process_request=wrap(process_request), **kwargs)
        served.append(made)
        return made

    with _SERVE_PATCH:
        wss.serve = serve  # type: ignore[misc,assignment]
        try:
            yield served
        finally:
            wss.serve = original  # type: ignore[misc]


def wrap_receive(connection: Any, wrap: Callable[[Callable[..., Any]], Callable[..., Any]]
                 ) -> None:
    """Replace a websocket connection's ``recv`` (what viser awaits for each message)
    with ``wrap(recv)``."""
    connection.recv = wrap(connection.recv)


def client_index_path() -> Path:
    """viser's built client page (what it serves for ``/``)."""
    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
