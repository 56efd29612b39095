"""The server as an attacker meets it: foreign Host names (DNS rebinding), other origins,
the share tunnel, oversized messages and uploads. Real sockets and websocket clients
against an in-process server; the browser side is in tests/browser/test_security_browser.py.
"""

from __future__ import annotations

import contextlib
import http.client
import ipaddress
import socket
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus

from app.sandbox import viser_compat as compat
from app.sandbox.security import MAX_INCOMING_MESSAGE_BYTES, AccessPolicy, parse_allowed
from app.sandbox.server import SandboxServer, ServeError
from app.sandbox.uploads import MAX_UPLOAD_BYTES, UPLOAD_PART_BYTES
from app.sandbox.wire import WireClient, has_surface
from qhcore.scene import shipped_dir
from tests.waiting import wait_for

PORT = 8080
HERE = ("127.0.0.1", PORT)


def refusal(policy: AccessPolicy, host: str | None, origin: str | None = None,
            websocket: bool = True, local: tuple[str, int] = HERE) -> str | None:
    headers: dict[str, str] = {}
    if host is not None:
        headers["Host"] = host
    if websocket:
        headers["Upgrade"] = "websocket"
    if origin is not None:
        headers["Origin"] = origin
    return policy.refusal(headers, local)


@pytest.mark.parametrize("host", [
    "127.0.0.1:8080", "localhost:8080", "LOCALHOST:8080", "[::1]:8080", "127.0.0.2:8080",
    "student.localhost:8080", "localhost.:8080",
])
def test_local_hosts_pass(host: str) -> None:
    assert refusal(AccessPolicy(), host, websocket=False) is None


@pytest.mark.parametrize("host", [
    "evil.example:8080",        # DNS rebinding: a name that resolves here is not this server
    "127.0.0.1.evil.example:8080", "localhost.evil.example:8080",
    "10.1.2.3:8080",            # an address that is not the one the request came in on
    "127.0.0.1:9999",           # another port
    "127.0.0.1:notaport", "",
])
def test_foreign_hosts_are_refused(host: str) -> None:
    assert refusal(AccessPolicy(), host, websocket=False) is not None
    assert refusal(AccessPolicy(), None, websocket=False) is not None


def test_lab_address_passes_when_the_request_arrived_on_it() -> None:
    """Bound to 0.0.0.0, students type the teacher's IP: Host is the address the request
    arrived on (an IP literal), which no rebinding name can be."""
    policy = AccessPolicy()
    assert refusal(policy, "192.168.1.10:8080", local=("192.168.1.10", 8080),
                   websocket=False) is None
    assert refusal(policy, "192.168.1.10:8080", local=("::ffff:192.168.1.10", 8080),
                   websocket=False) is None
    assert refusal(policy, "192.168.1.11:8080", local=("192.168.1.10", 8080),
                   websocket=False) is not None
    name = socket.gethostname()
    assert refusal(policy, f"{name}:8080", websocket=False) is None


@pytest.mark.parametrize(("origin", "ok"), [
    (None, True),                            # not a page (browsers always send Origin)
    ("http://127.0.0.1:8080", True),         # the sandbox's own page
    ("HTTP://127.0.0.1:8080", True),
    ("http://127.0.0.1:9999", False),        # another local port: another origin
    ("http://localhost:8080", False),        # same machine, other origin than Host
    ("https://127.0.0.1:8080", False),
    ("null", False),                         # sandboxed iframe, file://
    ("http://evil.example", False),
    ("file://", False),
])
def test_websocket_origin_must_be_the_pages_own(origin: str | None, ok: bool) -> None:
    assert (refusal(AccessPolicy(), "127.0.0.1:8080", origin) is None) == ok


def test_allow_origin_names_extra_origins_and_hosts() -> None:
    policy = AccessPolicy.from_allow_origin(("https://lab.school.example:8443", "pc7"))
    assert refusal(policy, "lab.school.example:8443", "https://lab.school.example:8443") is None
    assert refusal(policy, "pc7:8080", "http://pc7:8080") is None
    assert refusal(policy, "pc8:8080", "http://pc8:8080") is not None
    with pytest.raises(ValueError, match="not an http"):
        parse_allowed(("ftp://x",))
    with pytest.raises(ServeError, match="not an http"):
        SandboxServer(port=0, workers=0, allow_origins=("javascript://x",))


@pytest.fixture(scope="module")
def server() -> Iterator[SandboxServer]:
    srv = SandboxServer(port=0, workers=0)
    yield srv
    srv.stop()


def _get(port: int, host_header: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", "/", headers={"Host": host_header})
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def test_http_with_a_foreign_host_is_refused(server: SandboxServer) -> None:
    status, body = _get(server.port, f"evil.example:{server.port}")
    assert status == 403 and b"evil.example" in body
    status, body = _get(server.port, f"127.0.0.1:{server.port}")
    assert status == 200 and b"<html" in body.lower()
    assert any("evil.example" in r for r in server.policy.refusals)


def _connected(srv: SandboxServer, client: WireClient) -> Any:
    before = set(srv.sandboxes)
    client.hello()
    client.until(has_surface)
    new = set(srv.sandboxes) - before
    return srv.sandboxes[new.pop()] if new else None


def test_websocket_from_another_origin_is_refused(server: SandboxServer) -> None:
    with pytest.raises(InvalidStatus) as err:
        WireClient(server.url, origin="http://127.0.0.1:1")
    assert err.value.response.status_code == 403
    with pytest.raises(InvalidStatus) as err:
        WireClient(server.url, host_header=f"rebind.example:{server.port}")
    assert err.value.response.status_code == 403
    with pytest.raises(InvalidStatus) as err:  # two Host headers: which one is it?
        WireClient(server.url, extra_headers={"Host": f"rebind.example:{server.port}"})
    assert err.value.response.status_code == 403
    own = WireClient(server.url, origin=f"http://127.0.0.1:{server.port}")
    try:
        assert _connected(server, own) is not None
    finally:
        own.close()


def _share_attempts(monkeypatch: pytest.MonkeyPatch) -> tuple[list[Any], list[Any]]:
    """Record every share tunnel viser creates and every non-loopback connect()."""
    import viser._viser as viser_module

    tunnels: list[Any] = []
    outbound: list[Any] = []

    class RecordingTunnel:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            tunnels.append(args)

        def get_status(self) -> str:
            return "failed"  # so viser's request_share_url returns instead of waiting

        def __getattr__(self, name: str) -> Any:
            return lambda *a, **k: (lambda fn: fn)

    monkeypatch.setattr(viser_module, "ViserTunnel", RecordingTunnel)
    real_connect = socket.socket.connect

    def connect(sock: socket.socket, address: Any) -> Any:
        host = address[0] if isinstance(address, tuple) else str(address)
        try:
            local = ipaddress.ip_address(host).is_loopback
        except ValueError:
            local = host == "localhost"
        if not local:
            outbound.append(address)
        return real_connect(sock, address)

    monkeypatch.setattr(socket.socket, "connect", connect)
    return tunnels, outbound


def _ask_for_share_url(url: str) -> list[dict[str, Any]]:
    """Send the raw ShareUrlRequest a hand-made client can send; what came back."""
    c = WireClient(url)
    try:
        c.hello()
        c.drain(1.0)
        c.send("ShareUrlRequest")
        c.send("ShareUrlDisconnect")
        got: list[dict[str, Any]] = []
        t_end = time.monotonic() + 1.5  # the handlers run on viser's thread pool
        while time.monotonic() < t_end:
            with contextlib.suppress(TimeoutError):
                got += c.recv(timeout=0.2)
        return got
    finally:
        c.close()


def test_share_url_request_opens_no_tunnel(server: SandboxServer,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    tunnels, outbound = _share_attempts(monkeypatch)
    got = _ask_for_share_url(server.url)
    assert tunnels == [] and outbound == []
    assert not [m for m in got if m.get("type") == "ShareUrlUpdated" and m.get("share_url")]
    with pytest.raises(RuntimeError, match="never opens"):
        server.server.request_share_url()


def test_plain_viser_would_open_the_tunnel(monkeypatch: pytest.MonkeyPatch) -> None:
    """The control: the same message makes an unguarded viser server build its tunnel, so
    the test above would see an attempt."""
    import viser

    tunnels, _ = _share_attempts(monkeypatch)
    plain = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        _ask_for_share_url(f"http://127.0.0.1:{plain.get_port()}")
        assert len(tunnels) == 1
    finally:
        plain.stop()


def test_one_huge_message_closes_only_that_connection(server: SandboxServer) -> None:
    bad = WireClient(server.url)
    good = WireClient(server.url)
    try:
        bad.hello()
        good.hello()
        bad.drain(0.5)
        good.drain(0.5)
        bad.send_raw(b"\0" * (MAX_INCOMING_MESSAGE_BYTES + 1))
        with pytest.raises(ConnectionClosed) as err:
            bad.until(lambda _m: False, timeout=10)
        assert err.value.rcvd is not None and err.value.rcvd.code == 1009  # message too big
        good.set_gui("k_t (vortex)", 0.25)
        good.until(has_surface, timeout=30)  # the other tab is served as before
    finally:
        bad.close()
        good.close()


def _peak_rss_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return 0


def _upload(client: WireClient, name: str, content: bytes | None, declared: int) -> str:
    """Send a file as viser's page does: a start message, then 512 KiB parts."""
    transfer = str(uuid.uuid4())
    button = client.gui_uuid("Upload scene (.toml/.json)")
    n_parts = -(-declared // UPLOAD_PART_BYTES)
    client.send("FileTransferStartUpload", source_component_uuid=button,
                transfer_uuid=transfer, filename=name, mime_type="", size_bytes=declared,
                part_count=n_parts)
    part = b"x" * UPLOAD_PART_BYTES
    for i in range(n_parts):
        chunk = part if content is None else content[i * UPLOAD_PART_BYTES:
                                                     (i + 1) * UPLOAD_PART_BYTES]
        client.send("FileTransferPart", source_component_uuid=button, transfer_uuid=transfer,
                    part_index=i, content=chunk)
    return transfer


def test_a_50_mb_upload_is_refused_unread(server: SandboxServer) -> None:
    c = WireClient(server.url)
    try:
        sb = _connected(server, c)
        scene = sb.state.scene
        peak = _peak_rss_bytes()
        _upload(c, "huge.toml", None, 50 << 20)
        c.set_gui("k_t (vortex)", 0.125)  # after the parts: every part has been handled
        t0 = time.monotonic()
        while "over the" not in sb.state.message and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert "huge.toml" in sb.state.message and "1.0 MB limit" in sb.state.message
        client = next(cl for cid, cl in server.server.get_clients().items()
                      if server.sandboxes.get(cid) is sb)
        assert compat.unfinished_uploads(client.gui) == {}  # nothing buffered
        assert _peak_rss_bytes() - peak < 30 << 20  # the 50 MB never sat in memory
        assert sb.state.scene.name == scene.name
    finally:
        c.close()


def test_a_small_upload_still_loads(server: SandboxServer) -> None:
    from qhcore.scene import shipped_dir

    text = (shipped_dir() / "rankine_oval.toml").read_bytes()
    assert len(text) < MAX_UPLOAD_BYTES
    c = WireClient(server.url)
    try:
        sb = _connected(server, c)
        _upload(c, "oval.toml", text, len(text))
        t0 = time.monotonic()
        while sb.state.scene_key != "upload: oval.toml" and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert sb.state.scene_key == "upload: oval.toml"
    finally:
        c.close()


def test_an_upload_outside_the_limits_is_refused_in_one_line(server: SandboxServer) -> None:
    """A 3 x 400 corridor (aspect over 100) passes the file checks but not the scene's
    limits: one line naming the key, and the scene the tab shows stays."""
    text = b'name = "corridor"\nbounds = [[0, 0], [400, 3]]\n'
    c = WireClient(server.url)
    try:
        sb = _connected(server, c)
        before = sb.state.scene
        _upload(c, "corridor.toml", text, len(text))
        t0 = time.monotonic()
        while "Upload rejected" not in sb.state.message and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        msg = sb.state.message
        assert msg.startswith("Upload rejected: corridor.toml: bounds: the sides are 400 x 3"), msg
        assert "(at most 100)" in msg and "\n" not in msg
        assert sb.state.scene is before
    finally:
        c.close()


def test_dropdown_values_are_only_the_offered_options(server: SandboxServer,
                                                      tmp_path: Any) -> None:
    """A hand-made message could name any file on the server as 'the scene'."""
    secret = tmp_path / "teacher_notes.toml"
    secret.write_text('name = "secret"\nbounds = [[0, 0], [1, 1]]\n')
    c = WireClient(server.url)
    try:
        sb = _connected(server, c)
        before = sb.state.scene
        said = []
        # one that exists and one that does not: the same refusal, so it tells nothing
        for path in (secret, tmp_path / "no_such_file.toml"):
            sb.state.set_message("")
            c.set_gui("Scene", str(path))
            said.append(wait_for(lambda: sb.state.message, what="the refusal"))
        for msg in said:  # "Ignored Scene: '<the value, shortened>' is not one of ..."
            assert msg.startswith("Ignored Scene: ") and " is not one of its options" in msg
            assert not any(w in msg.lower() for w in ("exist", "no such", "expected a", "toml:"))
        assert said[0].split(" is not one of")[1] == said[1].split(" is not one of")[1]
        assert sb.state.scene is before
        sb.state.set_message("")
        c.set_gui("Surface", "<script>")
        wait_for(lambda: "Surface" in sb.state.message, what="the Surface refusal")
        assert sb.state.scene is before and sb.state.view.surface == "phi"
    finally:
        c.close()


def test_the_scene_the_server_started_with_can_be_chosen_again(tmp_path: Path) -> None:
    """``serve --scene PATH``: its entry is the file's stem (not where the teacher keeps
    it) and choosing it again after another scene reloads it, from memory."""
    lesson = tmp_path / "my_lesson.toml"
    lesson.write_text((shipped_dir() / "fig1_two_obstacles_kt0.toml").read_text().replace(
        'name = "', 'name = "My lesson: ', 1))
    srv = SandboxServer(str(lesson), port=0, workers=0)
    c = WireClient(srv.url)
    try:
        sb = _connected(srv, c)
        start = sb.state.scene
        assert start.name.startswith("My lesson")
        options = sb.gui.scene_select.options
        assert "my_lesson" in options and not any(str(tmp_path) in o for o in options)
        other = next(o for o in options if o != "my_lesson")
        c.set_gui("Scene", other)
        wait_for(lambda: sb.state.scene is not start, what="the other scene")
        lesson.unlink()  # chosen again, it is not read again
        c.set_gui("Scene", "my_lesson")
        wait_for(lambda: sb.state.scene is start, what="the start scene again")
        assert "No shipped scene" not in sb.state.message
    finally:
        c.close()
        srv.stop()


def _partial_upload(client: WireClient, declared: int, first_part: int, name: str = "a.toml"
                    ) -> str:
    """Announce an upload of two parts and send only the first (``first_part`` bytes)."""
    transfer = str(uuid.uuid4())
    button = client.gui_uuid("Upload scene (.toml/.json)")
    client.send("FileTransferStartUpload", source_component_uuid=button,
                transfer_uuid=transfer, filename=name, mime_type="", size_bytes=declared,
                part_count=2)
    client.send("FileTransferPart", source_component_uuid=button, transfer_uuid=transfer,
                part_index=0, content=b"x" * first_part)
    return transfer


def _held(server: SandboxServer, sb: Any) -> dict[str, int]:
    """The unfinished uploads viser buffers for a sandbox's tab: bytes by transfer."""
    client = next(cl for cid, cl in server.server.get_clients().items()
                  if server.sandboxes.get(cid) is sb)
    states = compat.unfinished_uploads(client.gui)
    return {k: sum(len(p) for p in s["parts"].values()) for k, s in list(states.items())}


def _handled(client: WireClient, sb: Any, k_t: float) -> None:
    """Every message sent before has been handled (they are handled in order)."""
    client.set_gui("k_t (vortex)", k_t)
    t0 = time.monotonic()
    while sb.state.scene.field.k_t != k_t and time.monotonic() - t0 < 30:
        time.sleep(0.02)


def test_a_tab_holds_one_unfinished_upload_of_at_most_its_size(
        server: SandboxServer, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tab that starts uploads and never finishes them (it once held 367 MiB): a new one
    replaces the last, parts beyond the size announced drop it, and it expires."""
    import app.sandbox.uploads as uploads_module

    c = WireClient(server.url)
    try:
        sb = _connected(server, c)
        for _ in range(20):
            last = _partial_upload(c, MAX_UPLOAD_BYTES, UPLOAD_PART_BYTES)
        _handled(c, sb, 0.31)
        assert _held(server, sb) == {last: UPLOAD_PART_BYTES}  # the newest only
        _partial_upload(c, 1000, MAX_INCOMING_MESSAGE_BYTES - 1000, "liar.toml")
        t0 = time.monotonic()
        while "liar.toml" not in sb.state.message and time.monotonic() - t0 < 30:
            time.sleep(0.02)
        assert "liar.toml: more bytes than it announced" in sb.state.message
        assert _held(server, sb) == {}  # dropped (and the last one replaced)
        monkeypatch.setattr(uploads_module, "UPLOAD_TIMEOUT_S", 0.2)
        _partial_upload(c, MAX_UPLOAD_BYTES, 1000, "slow.toml")
        t0 = time.monotonic()
        while "not finished" not in sb.state.message and time.monotonic() - t0 < 30:
            time.sleep(0.05)
        assert "slow.toml was not finished within" in sb.state.message
        assert _held(server, sb) == {}
        while not any("slow.toml" in m for m in sb.loop.stats.notified) and \
                time.monotonic() - t0 < 30:
            time.sleep(0.05)  # (the tab is told before it goes)
    finally:
        c.close()


def _threads() -> int:
    import threading

    return sum(1 for t in threading.enumerate() if t.name.startswith("qh-sandbox-loop"))


def _other_threads() -> list[str]:
    import threading

    return [th.name for th in threading.enumerate()
            if not th.name.startswith("ThreadPoolExecutor")]


def _rss_mb() -> float:
    import gc

    gc.collect()  # a closed tab's sandbox is a web of closures: the collector frees it
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def test_connections_per_address_are_limited_and_freed() -> None:
    """Real websockets from one address: beyond the limit the handshake is refused with a
    403 saying why, nothing is made for a refused one, a closed one frees its place, and
    round after round of opening and closing leaves no threads or memory behind."""
    srv = SandboxServer(port=0, workers=0, max_connections_per_address=4)
    limit = srv.policy.connections
    rss: list[float] = []
    threads: list[int] = []
    try:
        for round_ in range(4):
            tabs = [WireClient(srv.url) for _ in range(4)]
            for t in tabs:
                t.hello()
            for _ in range(10):
                with pytest.raises(InvalidStatus) as err:
                    WireClient(srv.url)
                assert err.value.response.status_code == 403
                assert b"too many connections from 127.0.0.1" in err.value.response.body
            assert len(srv.server.get_clients()) == 4 and limit.open_from("127.0.0.1") == 4
            if round_ == 0:  # a closed one frees its place
                tabs.pop().close()
                t0 = time.monotonic()
                while limit.open_from("127.0.0.1") > 3 and time.monotonic() - t0 < 10:
                    time.sleep(0.02)
                tabs.append(WireClient(srv.url))
                tabs[-1].hello()
            for t in tabs:
                t.until(has_surface)
                t.close()
            t0 = time.monotonic()
            while (srv.sandboxes or _threads() or limit.total()) and time.monotonic() - t0 < 30:
                time.sleep(0.05)
            assert srv.sandboxes == {} and _threads() == 0 and limit.total() == 0
            rss.append(_rss_mb())
            # (viser's thread pool grows up to its 32 threads as it pleases, timers and the
            # clients' threads end a moment later)
            t0 = time.monotonic()
            while len(_other_threads()) > (threads[0] if threads else 1 << 30) and \
                    time.monotonic() - t0 < 10:
                time.sleep(0.05)
            threads.append(len(_other_threads()))
        assert limit.refused == 40
        assert rss[-1] - rss[1] < 20, rss  # no growth round after round
        assert threads[-1] <= threads[0], _other_threads()
    finally:
        srv.stop()


def test_the_limit_is_a_serve_option(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli.main import main
    from app.sandbox.security import MAX_CONNECTIONS_PER_ADDRESS

    assert MAX_CONNECTIONS_PER_ADDRESS == 64  # a class behind one NAT address fits
    assert main(["serve", "--max-connections-per-address", "0"]) == 2
    assert "--max-connections-per-address" in capsys.readouterr().err


def test_new_connections_wait_their_turn(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beyond a burst, new websockets from one address wait in their handshake (a class
    arriving at once is spread out); one whose turn would come too late is refused."""
    import threading

    import app.sandbox.security as sec

    monkeypatch.setattr(sec, "NEW_CONNECTION_BURST", 2)
    monkeypatch.setattr(sec, "NEW_CONNECTIONS_PER_S", 5.0)
    monkeypatch.setattr(sec, "MAX_HANDSHAKE_WAIT_S", 0.3)
    srv = SandboxServer(port=0, workers=0)
    tabs: list[WireClient] = []
    refused: list[bytes] = []

    def open_one() -> None:
        try:
            tabs.append(WireClient(srv.url))
        except InvalidStatus as err:
            refused.append(err.response.body)

    try:
        # four at once: two in the burst, one a turn (0.2 s) later, one two turns later
        threads = [threading.Thread(target=open_one) for _ in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(30)
        limit = srv.policy.connections
        assert len(tabs) == 3 and limit.paced == 1 and limit.refused == 1
        assert b"too many new connections from 127.0.0.1" in refused[0]
    finally:
        for tab in tabs:
            tab.close()
        srv.stop()


def test_new_tabs_panels_are_built_one_at_a_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """viser calls on_client_connect from up to 32 threads; six tabs opening at once had
    their panels built side by side, crowding out the tabs already dragging."""
    import threading

    import app.sandbox.security as sec

    monkeypatch.setattr(sec, "NEW_CONNECTION_BURST", 8)
    busy, most = [0], [0]
    guard = threading.Lock()
    real = SandboxServer._make

    def make(self: SandboxServer, *args: Any, **kwargs: Any) -> Any:
        with guard:
            busy[0] += 1
            most[0] = max(most[0], busy[0])
        try:
            time.sleep(0.05)  # a panel that takes a while to build
            return real(self, *args, **kwargs)
        finally:
            with guard:
                busy[0] -= 1

    monkeypatch.setattr(SandboxServer, "_make", make)
    srv = SandboxServer(port=0, workers=0)
    tabs: list[WireClient] = []
    try:
        def open_one() -> None:
            tab = WireClient(srv.url)
            tab.hello()
            tabs.append(tab)

        threads = [threading.Thread(target=open_one) for _ in range(6)]
        for th in threads:
            th.start()
        for th in threads:
            th.join(30)
        t_end = time.monotonic() + 30
        while len(srv.sandboxes) < 6 and time.monotonic() < t_end:
            time.sleep(0.02)
        assert len(srv.sandboxes) == 6
        assert most[0] == 1
    finally:
        for tab in tabs:
            tab.close()
        srv.stop()


@contextlib.contextmanager
def _flooding_and_other_tab() -> Iterator[tuple[WireClient, Any, WireClient, Any]]:
    """A server of its own with two connected tabs: ``(flood, its sandbox, other, its
    sandbox)``, closed in the order a server that stopped reading the flooding tab needs."""
    srv = SandboxServer(port=0, workers=0)
    flood, other = WireClient(srv.url), WireClient(srv.url)
    try:
        yield flood, _connected(srv, flood), other, _connected(srv, other)
    finally:
        other.close()
        srv.stop()  # (before: the flooding tab's close would wait for a server not reading)
        flood.close()


def test_a_tab_that_sends_too_many_messages_of_any_kind_is_read_slower(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The message budget holds for every kind (here camera reports, which the edit budget
    does not count): beyond it the tab is read no further for the while, its edits too;
    another tab is read as usual."""
    import app.sandbox.security as sec

    monkeypatch.setattr(sec, "MESSAGE_BURST", 30)
    monkeypatch.setattr(sec, "MESSAGES_PER_S", 1e-3)
    with _flooding_and_other_tab() as (flood, a, other, b):
        flood.set_gui("k_t (vortex)", 0.25)
        wait_for(lambda: a.state.scene.field.k_t == 0.25, what="the first edit")
        for _ in range(40):  # over the budget, with the message before this one
            flood.hello()
        flood.set_gui("k_t (vortex)", 0.75)
        other.set_gui("k_t (vortex)", 1.25)
        _handled(other, b, 1.5)
        time.sleep(0.5)
        assert b.state.scene.field.k_t == 1.5  # the other tab is read as usual ...
        assert a.state.scene.field.k_t == 0.25  # ... the flooding one no further


def test_a_tab_that_sends_edits_too_fast_is_read_slower(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Panel events have a budget of their own per tab (each is work for the server): a
    tab beyond it is read no further for the while (here: for good), its other messages
    too; another tab's edits go through as usual."""
    import app.sandbox.security as sec

    monkeypatch.setattr(sec, "EDIT_BURST", 5)
    monkeypatch.setattr(sec, "EDITS_PER_S", 1e-3)
    with _flooding_and_other_tab() as (flood, a, other, b):
        values = [0.1 * (i + 1) for i in range(20)]
        for v in values:
            flood.set_gui("k_t (vortex)", v)
        t0 = time.monotonic()
        while a.state.scene.field.k_t != values[4] and time.monotonic() - t0 < 30:
            time.sleep(0.02)
        other.set_gui("k_t (vortex)", 1.25)
        _handled(other, b, 1.5)
        assert b.state.scene.field.k_t == 1.5  # the other tab is read as usual ...
        assert a.state.scene.field.k_t == values[4]  # ... the flood stopped at its budget
