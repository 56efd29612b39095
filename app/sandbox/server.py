"""The viser server: one sandbox per browser tab (default) or one shared by every tab.

A sandbox is a :class:`~app.sandbox.state.SandboxState`, its panel and its loop thread.
Per tab, everything lives on the client's own handles (``client.scene``/``client.gui``)
and is torn down on disconnect; with ``--shared`` one sandbox draws on
``server.scene``/``gui``. All sandboxes share one :class:`~app.sandbox.compute.ComputePool`
of worker processes for the field layers.

Safe by default (:mod:`app.sandbox.security`): it binds 127.0.0.1 unless told otherwise,
refuses pages and websockets from other origins and Host names that are not this server,
never opens viser's share tunnel, caps uploads (:data:`app.sandbox.uploads.MAX_UPLOAD_BYTES`),
messages per tab and tabs per client address.
"""

from __future__ import annotations

import signal
import socket
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType

import viser

from app.sandbox import viser_compat as compat
from app.sandbox.allocator import keep_freed_memory
from app.sandbox.camera import fly, overview_pose
from app.sandbox.compute import ComputePool
from app.sandbox.inbound import InboundGate
from app.sandbox.layers.context import DrawTarget
from app.sandbox.loop import SandboxLoop
from app.sandbox.panel import GuiHandles, build_panel, inputs, wire
from app.sandbox.scene_menu import SceneMenu
from app.sandbox.security import (
    MAX_CONNECTIONS_PER_ADDRESS,
    AccessPolicy,
    disable_share_tunnel,
    forget_listening,
    guarded_websockets,
    keep_listening_private,
)
from app.sandbox.state import SandboxState
from app.sandbox.uploads import limit_uploads
from qhcore.scene import Scene, SceneError, resolve_scene

STOP_TIMEOUT_S = 2.0
"""Ctrl-C or SIGTERM ends the server within this, clients connected or not."""


class ServeError(Exception):
    """The server cannot start: a bad scene, a busy port, a bad option (one line)."""


@dataclass
class Sandbox:
    state: SandboxState
    gui: GuiHandles
    loop: SandboxLoop

    def close(self) -> None:
        self.state.close()


def _check_port(host: str, port: int) -> None:
    """Fail early and clearly on a busy port (viser itself would silently try the next)."""
    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as err:
            raise ServeError(
                f"cannot listen on {host}:{port}: {err.strerror or err} "
                f"(is another server running? try --port {port + 1})") from None


def _scene_key(scene_arg: str) -> str:
    path = Path(scene_arg)
    return path.stem if path.suffix in (".toml", ".json") else scene_arg


class SandboxServer:
    """Owns the viser server, the compute pool and the sandboxes; ``stop()`` ends all."""

    def __init__(self, scene: str | Scene = "fig4_holonomic_go_round", host: str = "127.0.0.1",
                 port: int = 8080, shared: bool = False, verbose: bool = False,
                 allow_origins: tuple[str, ...] = (), workers: int | None = None,
                 max_connections_per_address: int = MAX_CONNECTIONS_PER_ADDRESS) -> None:
        if isinstance(scene, Scene):
            self.scene, self.scene_key = scene, scene.name
        else:
            try:
                self.scene = resolve_scene(scene)
            except SceneError as err:
                raise ServeError(str(err)) from None
            self.scene_key = _scene_key(scene)
        if workers is not None and not 0 <= workers <= 64:
            raise ServeError(f"--workers: must be between 0 and 64, got {workers}")
        try:
            self.policy = AccessPolicy.from_allow_origin(allow_origins,
                                                         max_connections_per_address)
        except ValueError as err:
            raise ServeError(str(err)) from None
        self.gate = InboundGate()
        self.policy = replace(self.policy, gate=self.gate)
        _check_port(host, port)
        self.shared = shared
        with guarded_websockets(self.policy) as served:
            self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self._listening = keep_listening_private(served)
        disable_share_tunnel(self.server)
        if port != 0 and self.server.get_port() != port:
            self.server.stop()
            forget_listening(self._listening)
            raise ServeError(f"cannot listen on {host}:{port}: port is busy")
        self.host = host
        self.port = self.server.get_port()
        self.pool = ComputePool(workers)
        self.pool.start()
        self.server.gui.configure_theme(show_share_button=False, control_width="medium")
        self.server.gui.main_panel.dock_right()  # docked: the panel never covers the view
        self._lock = threading.Lock()
        self._building = threading.Lock()
        """New tabs' panels are built one at a time (viser calls on_client_connect from up
        to 32 threads: a burst of tabs would crowd out the tabs already dragging)."""
        self.sandboxes: dict[int, Sandbox] = {}
        """Per-tab sandboxes by client id (empty with --shared)."""
        self._connecting: set[int] = set()
        """Tabs whose sandbox is being made (a tab may leave before it is ready)."""
        self.shared_sandbox: Sandbox | None = None
        self._init_camera()
        if shared:
            self.shared_sandbox = self._make(self.server.scene, self.server.gui,
                                             self.server.atomic, self._all_clients,
                                             self.server.flush, tab=-1)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port}"

    def _init_camera(self) -> None:
        position, look_at = overview_pose(self.scene)
        self.server.initial_camera.look_at = look_at
        self.server.initial_camera.position = position
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def _all_clients(self) -> list[viser.ClientHandle]:
        return list(self.server.get_clients().values())

    def _make(self, scene_api: viser.SceneApi, gui_api: viser.GuiApi, atomic: object,
              clients: object, flush: object, tab: int) -> Sandbox:
        state = SandboxState(scene=self.scene, initial_scene=self.scene, scene_key=self.scene_key,
                             selected=0 if self.scene.obstacles else None)
        menu = SceneMenu.for_start(self.scene_key, self.scene)
        handles = build_panel(gui_api, menu)
        wire(handles, state, menu)
        self.gate.register(inputs(handles), state.set_message)
        limit_uploads(gui_api, handles.upload, state)
        target = DrawTarget(scene=scene_api, gui=gui_api, atomic=atomic,  # type: ignore[arg-type]
                            clients=clients, flush=flush)  # type: ignore[arg-type]
        loop = SandboxLoop(state, target, handles, self.scene_key, pool=self.pool, tab=tab)
        loop.start()
        return Sandbox(state, handles, loop)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self.shared:
            sb = self.shared_sandbox
            assert sb is not None
            self._welcome(client, sb)
            return
        client.gui.configure_theme(show_share_button=False, control_width="medium")
        client.gui.main_panel.dock_right()
        cid = client.client_id
        with self._lock:
            self._connecting.add(cid)
        with self._building:
            here = cid in self.server.get_clients()
            with self._lock:
                if cid not in self._connecting or not here:  # it left while waiting
                    self._connecting.discard(cid)
                    return
            sb = self._make(client.scene, client.gui, client.atomic, lambda: [client],
                            client.flush, tab=cid)
        here = cid in self.server.get_clients()  # (viser drops a client before its disconnect)
        with self._lock:
            gone = cid not in self._connecting or not here
            self._connecting.discard(cid)
            if not gone:
                self.sandboxes[cid] = sb
        if gone:  # it left while its panel was built (its disconnect found nothing to end)
            self._end_tab(cid, sb)
            return
        self._welcome(client, sb)

    def _welcome(self, client: viser.ClientHandle, sb: Sandbox) -> None:
        """A new tab: the overview (and viser's Reset View) for its scene; label layout
        follows its camera."""
        fly(client.camera, overview_pose(sb.state.scene))
        client.camera.on_update(lambda _cam: sb.loop.camera_moved())
        sb.state.request_camera("overview")  # framed for its aspect once it reports it

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            sb = self.sandboxes.pop(client.client_id, None)
            self._connecting.discard(client.client_id)
        self._end_tab(client.client_id, sb)

    def _end_tab(self, client_id: int, sb: Sandbox | None) -> None:
        """A tab is gone: its sandbox (if it had one yet) ends, its compute turn too."""
        if sb is not None:
            self.gate.forget(inputs(sb.gui))
            sb.close()
        self.pool.forget(client_id)

    def sandbox_for(self, client_id: int) -> Sandbox | None:
        """The sandbox a client sees (the shared one with --shared)."""
        if self.shared_sandbox is not None:
            return self.shared_sandbox
        with self._lock:
            return self.sandboxes.get(client_id)

    def stop(self) -> None:
        """End every sandbox, the workers and the server (about a second at most)."""
        with self._lock:
            boxes = list(self.sandboxes.values())
            self.sandboxes.clear()
        if self.shared_sandbox is not None:
            boxes.append(self.shared_sandbox)
        for sb in boxes:
            sb.close()
        self.pool.close()  # loops waiting for a frame wake up and end
        self._drop_connections()
        self.server.stop()
        forget_listening(self._listening)

    def _drop_connections(self) -> None:
        """Abort every client's connection at once. viser's own stop closes them politely
        and waits up to 6 s for a tab that is not reading (its send buffer full); a
        stopping server owes a tab no goodbye (the page reconnects when it comes back)."""
        compat.abort_connections(self.server, 0.5)


def serve(scene: str = "fig4_holonomic_go_round", host: str = "127.0.0.1", port: int = 8080,
          shared: bool = False, allow_origins: tuple[str, ...] = (),
          workers: int | None = None,
          max_connections_per_address: int = MAX_CONNECTIONS_PER_ADDRESS) -> int:
    """Run the sandbox until Ctrl-C (SIGINT) or SIGTERM; either ends it within
    :data:`STOP_TIMEOUT_S`. A bad scene, option or busy port raises :class:`ServeError`."""
    keep_freed_memory()  # no page-fault storm on every update (see app/sandbox/allocator.py)
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        sandbox = SandboxServer(scene, host, port, shared, allow_origins=allow_origins,
                                workers=workers,
                                max_connections_per_address=max_connections_per_address)
        mode = "one scene shared by every tab" if shared else "one sandbox per browser tab"
        print(f"qh-sandbox: serving {sandbox.scene_key!r} ({mode}) at {sandbox.url}",
              flush=True)
        print("Press Ctrl-C to stop.", flush=True)
        try:
            while not stop.wait(0.5):
                pass
        finally:
            t0 = time.monotonic()
            sandbox.stop()
            print(f"\nqh-sandbox: stopped ({time.monotonic() - t0:.1f} s)", flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
