"""What keeps web pages, other hosts and uploads out: origin and host checks, no tunnel.

The sandbox trusts no page but its own. viser 1.1 accepts a websocket from any page and
any Host header, and answers a client's ``ShareUrlRequest`` by opening its share tunnel
(a public URL). This module closes both:

* :class:`AccessPolicy` checks every HTTP request and websocket upgrade before viser sees
  it. The Host header must name this server: a loopback address, the address the request
  arrived on (an IP literal), ``localhost`` (or ``*.localhost``), this machine's host
  name, or a name given with ``--allow-origin``; its port must be the server's. A name
  that merely resolves here (DNS rebinding: ``evil.example`` -> 127.0.0.1) is refused.
  A websocket upgrade that carries an Origin must come from the page it was served to:
  ``http://`` plus the same host and port as its Host header, or an origin given with
  ``--allow-origin``. (Browsers always send Origin on a websocket handshake; a request
  without one is not a page's, so it passes.) Refusals are 403 with a one-line reason.
  Incoming websocket messages are capped at :data:`MAX_INCOMING_MESSAGE_BYTES` (the
  browser sends uploads in 512 KiB parts), so one message cannot take 50 MB, and each
  connection is read at most :data:`MESSAGES_PER_S` messages a second after a burst, so
  a client flooding the server slows itself, not the other tabs. One client address may
  hold at most :data:`MAX_CONNECTIONS_PER_ADDRESS` websockets at once
  (:class:`ConnectionLimit`; every tab is a sandbox with its panel, loop and frames, so a
  script opening hundreds took the server from 400 to 955 MiB); more are refused with a
  403 that says why, before viser sees them. New ones open at
  :data:`NEW_CONNECTIONS_PER_S` after a burst (the others wait in their handshake), so a
  storm of tabs opening at once does not stall the tabs already there.
* :func:`disable_share_tunnel` removes viser's share handlers and replaces
  ``request_share_url``: no client message, button or option opens an outbound
  connection.

viser builds its websockets server inside its constructor, with no hook for
``process_request``; :func:`guarded_websockets` puts the policy in front for the duration
of that constructor only (:func:`app.sandbox.viser_compat.websockets_serve_hook`). The
same hook serves the sandbox's own version of the page (:mod:`app.sandbox.page`).
"""

from __future__ import annotations

import asyncio
import contextlib
import http
import ipaddress
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import viser
from websockets.asyncio.server import ServerConnection
from websockets.http11 import Request, Response

from app.sandbox import viser_compat as compat
from app.sandbox.page import page_handler

__all__ = [
    "MAX_CONNECTIONS_PER_ADDRESS",
    "MAX_INCOMING_MESSAGE_BYTES",
    "AccessPolicy",
    "ConnectionLimit",
    "disable_share_tunnel",
    "forget_listening",
    "guarded_websockets",
    "keep_listening_private",
    "parse_allowed",
]

MAX_INCOMING_MESSAGE_BYTES = 2 << 20
"""Largest websocket message a client may send, bytes (an upload part is 512 KiB)."""

log = logging.getLogger("qh-sandbox")


def _split_host(value: str) -> tuple[str, int | None]:
    """``("name", port)`` of a Host header or netloc (IPv6 in brackets); port None if absent.

    >>> _split_host("LocalHost:8080"), _split_host("[::1]:80"), _split_host("a.b")
    (('localhost', 8080), ('::1', 80), ('a.b', None))
    """
    value = value.strip().lower()
    if value.startswith("["):
        host, _, rest = value[1:].partition("]")
        port_text = rest[1:] if rest.startswith(":") else ""
    else:
        host, _, port_text = value.rpartition(":") if value.count(":") == 1 else (value, "", "")
    try:
        port = int(port_text) if port_text else None
    except ValueError:
        port = -1  # a malformed port never matches
    return host.rstrip("."), port


def _ip(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(text)
    except ValueError:
        return None


def _count(headers: Any, name: str) -> int:
    """How many times a header occurs (``headers`` a websockets Headers or a dict)."""
    get_all = getattr(headers, "get_all", None)
    if get_all is not None:
        return len(get_all(name))
    return int(headers.get(name) is not None)


def parse_allowed(entries: tuple[str, ...]) -> tuple[frozenset[str], frozenset[str]]:
    """``--allow-origin`` values -> (origins ``scheme://host[:port]``, host names).

    A full origin (``https://lab.example:8443``) allows that exact websocket Origin and its
    host name in the Host header; a bare name (``lab-pc``) allows the name as a host (its
    origin is then ``http://name:<server port>``, same-origin as usual).

    >>> origins, hosts = parse_allowed(("https://Lab.example:8443", "pc7"))
    >>> sorted(origins), sorted(hosts)
    (['https://lab.example:8443'], ['lab.example', 'pc7'])
    """
    origins: set[str] = set()
    hosts: set[str] = set()
    for raw in entries:
        text = raw.strip()
        if "://" in text:
            parts = urlsplit(text)
            if parts.scheme not in ("http", "https") or not parts.hostname:
                raise ValueError(f"--allow-origin: not an http(s) origin: {raw!r}")
            origins.add(f"{parts.scheme}://{parts.netloc.lower()}")
            hosts.add(parts.hostname.lower().rstrip("."))
        elif text:
            hosts.add(_split_host(text)[0])
    return frozenset(origins), frozenset(hosts)


def _local_names() -> frozenset[str]:
    names = {"localhost"}
    for get in (socket.gethostname, socket.getfqdn):
        try:
            name = get().lower().rstrip(".")
        except OSError:
            continue
        if name:
            names.add(name)
    return frozenset(names)


MAX_CONNECTIONS_PER_ADDRESS = 64
"""Websocket connections (tabs) one client address may hold at once (``serve
--max-connections-per-address``). A class behind one NAT address, 30 students with two
tabs each, or a teacher with many tabs stays under it. Behind a reverse proxy every tab
comes from the proxy's address: raise it there."""


def _client_ip(connection: ServerConnection) -> str:
    """The peer's IP address (an IPv4-mapped IPv6 address as IPv4), or "?" if unknown."""
    try:
        text = str(connection.remote_address[0])
    except (TypeError, IndexError, OSError):
        return "?"
    ip = _ip(text)
    mapped = getattr(ip, "ipv4_mapped", None)
    return str(mapped if mapped is not None else ip if ip is not None else text)


class _Bucket:
    """A token bucket: :meth:`delay` says how long to wait before the next item."""

    def __init__(self, rate: float, burst: int) -> None:
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.last = float(burst), time.monotonic()

    def _refill(self) -> None:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now

    def wait(self) -> float:
        """How long the next item would wait (nothing is taken)."""
        self._refill()
        return 0.0 if self.tokens >= 1.0 else (1.0 - self.tokens) / self.rate

    def delay(self) -> float:
        """How long the next item waits; it is taken."""
        wait = self.wait()
        self.tokens -= 1.0
        return wait

    def full(self) -> bool:
        self._refill()
        return self.tokens >= self.burst


NEW_CONNECTIONS_PER_S = 6.0
"""New websockets one address may open per second after a burst of
:data:`NEW_CONNECTION_BURST`; more wait their turn in the handshake (they are not refused).
Each new tab costs the server about 50 ms of its interpreter (its panel, its first frame):
62 opened at once halved another tab's frame rate for seconds. A class arriving together
or every tab reconnecting after a restart is spread out instead."""
NEW_CONNECTION_BURST = 4
"""New websockets one address may open at once. 16 at once (each tab's panel and first
frame sharing the interpreter with the tabs already there) took another tab's p95 drag
latency to 3.4-4x its quiet value; 4, with panels built one at a time, to 1.8-2x."""
MAX_HANDSHAKE_WAIT_S = 8.0
"""A new connection that would wait longer is refused (websockets gives a handshake 10 s)."""


class ConnectionLimit:
    """How many websockets each client address holds; at most ``per_address`` at once,
    opened at :data:`NEW_CONNECTIONS_PER_S` after a burst.

    A connection counts from its handshake (waiting for its turn included) until its
    socket is closed, whoever closes it; a refused one never counts (websockets answers it
    and closes it: viser never sees it, so no sandbox, no loop, no buffers are made for it).
    """

    def __init__(self, per_address: int = MAX_CONNECTIONS_PER_ADDRESS) -> None:
        if per_address < 1:
            raise ValueError(f"--max-connections-per-address: must be at least 1, got "
                             f"{per_address}")
        self.per_address = per_address
        self.refused = 0
        """Connections refused so far."""
        self.paced = 0
        """Connections that waited for their turn."""
        self._open: dict[str, int] = {}
        self._new: dict[str, _Bucket] = {}
        self._lock = threading.Lock()
        self._waiters: set[asyncio.Task[None]] = set()

    def pace(self, address: str) -> float | None:
        """Seconds a new connection from ``address`` waits before its handshake goes on
        (0: at once), or None when it would wait too long (refuse it)."""
        with self._lock:
            for other in [a for a, b in self._new.items() if a not in self._open and b.full()]:
                del self._new[other]  # (forget idle addresses)
            bucket = self._new.setdefault(
                address, _Bucket(NEW_CONNECTIONS_PER_S, NEW_CONNECTION_BURST))
            if bucket.wait() > MAX_HANDSHAKE_WAIT_S:
                self.refused += 1
                return None
            wait = bucket.delay()
            self.paced += wait > 0.0
            return wait

    def open_from(self, address: str) -> int:
        with self._lock:
            return self._open.get(address, 0)

    def total(self) -> int:
        with self._lock:
            return sum(self._open.values())

    def acquire(self, address: str) -> bool:
        with self._lock:
            n = self._open.get(address, 0)
            if n >= self.per_address:
                self.refused += 1
                return False
            self._open[address] = n + 1
            return True

    def release(self, address: str) -> None:
        with self._lock:
            n = self._open.get(address, 0) - 1
            if n > 0:
                self._open[address] = n
            else:
                self._open.pop(address, None)

    def hold(self, connection: ServerConnection, address: str) -> None:
        """Count ``connection`` (acquired) until its socket closes (called on the server's
        event loop, from the handshake)."""
        async def release_when_closed() -> None:
            try:
                await connection.wait_closed()
            finally:
                self.release(address)

        task = asyncio.get_running_loop().create_task(release_when_closed())
        self._waiters.add(task)  # (the loop keeps only a weak reference to a task)
        task.add_done_callback(self._waiters.discard)


@dataclass(frozen=True)
class AccessPolicy:
    """Which Host headers and websocket Origins the server accepts (see the module doc)."""

    allowed_origins: frozenset[str] = frozenset()
    """Extra websocket origins, ``scheme://host[:port]`` lower case (``--allow-origin``)."""
    allowed_hosts: frozenset[str] = frozenset()
    """Extra host names for the Host header (``--allow-origin``)."""
    local_names: frozenset[str] = field(default_factory=_local_names)
    """``localhost`` and this machine's names."""
    refusals: list[str] = field(default_factory=list, compare=False)
    """The last refusal reasons (a short log for tests and the console)."""
    gate: Callable[[Any], Any] | None = field(default=None, compare=False)
    """Checks each incoming message's bytes: returns what to pass on, or None to drop it
    (:class:`app.sandbox.inbound.InboundGate`)."""
    connections: ConnectionLimit = field(default_factory=ConnectionLimit, compare=False)
    """Websockets per client address (see :data:`MAX_CONNECTIONS_PER_ADDRESS`)."""

    @classmethod
    def from_allow_origin(cls, entries: tuple[str, ...] = (),
                          per_address: int = MAX_CONNECTIONS_PER_ADDRESS) -> AccessPolicy:
        origins, hosts = parse_allowed(entries)
        return cls(allowed_origins=origins, allowed_hosts=hosts,
                   connections=ConnectionLimit(per_address))

    def _host_ok(self, host: str, local_ip: str | None) -> bool:
        if host in self.allowed_hosts or host in self.local_names or host.endswith(".localhost"):
            return True
        ip = _ip(host)
        if ip is None:
            return False  # a name we do not know: DNS rebinding looks like this
        if ip.is_loopback:
            return True
        here = _ip(local_ip or "")
        if here is not None and getattr(here, "ipv4_mapped", None) is not None:
            here = here.ipv4_mapped  # type: ignore[union-attr]
        return here is not None and ip == here

    def refusal(self, headers: Any, local_address: tuple[Any, ...] | None) -> str | None:
        """Why a request must be refused (one line), or None when it may pass.

        ``headers`` maps header names to values (case-insensitive ``get``);
        ``local_address`` is the server socket's ``(ip, port, ...)`` it arrived on.
        """
        local_ip = str(local_address[0]) if local_address else None
        port = int(local_address[1]) if local_address else None
        if _count(headers, "Host") > 1 or _count(headers, "Origin") > 1:
            return "several Host or Origin headers"
        host_header = headers.get("Host")
        if not host_header:
            return "no Host header"
        host, host_port = _split_host(host_header)
        if host_port is None:
            host_port = 80
        if not self._host_ok(host, local_ip):
            return f"Host {host_header!r} is not this server (start it with --allow-origin)"
        if port is not None and host_port != port and host not in self.allowed_hosts:
            return f"Host {host_header!r} names another port"
        if (headers.get("Upgrade") or "").lower() != "websocket":
            return None
        origin = headers.get("Origin")
        if origin is None:
            return None  # not a browser page (browsers always send Origin here)
        origin = origin.strip().lower()
        if origin in self.allowed_origins:
            return None
        parts = urlsplit(origin)
        if origin == "null" or parts.scheme != "http" or not parts.hostname:
            return f"websocket from origin {origin!r} refused"
        o_host, o_port = _split_host(parts.netloc)
        if (o_host, o_port or 80) != (host, host_port):
            return f"websocket from another origin ({origin!r}) refused"
        return None

    def wrap(self, inner: Callable[..., Any] | None) -> Callable[..., Any]:
        """A websockets ``process_request`` that applies the policy, then calls ``inner``."""

        def refuse(connection: ServerConnection, reason: str) -> Response:
            self.refusals.append(reason)
            del self.refusals[:-20]
            log.warning("qh-sandbox: refused a request: %s", reason)
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"Forbidden: {reason}\n")

        def process_request(connection: ServerConnection, request: Request) -> Response | None:
            reason = self.refusal(request.headers, connection.local_address)
            if reason is not None:
                return refuse(connection, reason)
            if (request.headers.get("Upgrade") or "").lower() != "websocket":
                return None if inner is None else inner(connection, request)
            ip = _client_ip(connection)
            limit = self.connections
            if not limit.acquire(ip):
                return refuse(connection, f"too many connections from {ip} (at most "
                              f"{limit.per_address} at once; close some tabs, or start "
                              "the server with --max-connections-per-address)")
            limit.hold(connection, ip)
            wait = limit.pace(ip)
            if wait is None:
                return refuse(connection, f"too many new connections from {ip} at once "
                              f"(they open at {NEW_CONNECTIONS_PER_S:g} a second); try again")
            connection.protocol.max_message_size = MAX_INCOMING_MESSAGE_BYTES
            compat.wrap_receive(connection, lambda recv: _throttled(
                connection, recv, lambda raw: raw if self.gate is None else self.gate(raw)))
            if wait == 0.0:
                return None if inner is None else inner(connection, request)

            async def in_turn() -> Response | None:  # a connection waits in its handshake
                await asyncio.sleep(wait)
                return None if inner is None else inner(connection, request)

            return in_turn()  # type: ignore[return-value]

        return process_request


MESSAGES_PER_S = 300.0
"""Sustained rate of messages a client may send (a browser sends camera reports, drags
and slider moves at well under 150/s); a faster client is read more slowly."""
MESSAGE_BURST = 600
"""Messages a client may send at once before the rate applies."""
EDITS_PER_S = 50.0
"""Sustained rate of panel events (slider moves, clicks, choices: ``GuiUpdateMessage``) a
client may send. Each one is work for the server (a scene edit is validated, the panel
synced, the frame redone) where a camera report is not; a page sends a control's moves at
most every 50 ms and people click far slower. A thousand clicks at once took a fifth of
the server's interpreter while the other tabs dragged."""
EDIT_BURST = 100
"""Panel events a client may send at once before :data:`EDITS_PER_S` applies."""
_EDIT_TAG = b"GuiUpdateMessage"


def _throttled(connection: ServerConnection, recv: Callable[..., Any],
               gate: Callable[[Any], Any] = lambda raw: raw) -> Callable[..., Any]:
    """A connection's ``recv`` behind token buckets: beyond :data:`MESSAGES_PER_S` (or
    :data:`EDITS_PER_S` panel events) the server waits before reading that connection's
    next message, so a flooding client is slowed by TCP back-pressure, its own messages
    in order, while every other connection is read as usual (no thread is held). The wait
    ends early when the connection closes (a stopping server aborts them all). Each message
    then passes ``gate``, which returns what to pass on or None to drop it (a dropped one
    counts against the buckets all the same). ``recv`` is the connection's own."""
    messages = _Bucket(MESSAGES_PER_S, MESSAGE_BURST)
    edits = _Bucket(EDITS_PER_S, EDIT_BURST)

    async def recv_throttled(*args: Any, **kwargs: Any) -> Any:
        while True:
            message = await recv(*args, **kwargs)
            wait = messages.delay()
            # the type comes first in a page's message (a map: "type", then the rest)
            if isinstance(message, bytes | bytearray) and _EDIT_TAG in message[:48]:
                wait = max(wait, edits.delay())
            if wait > 0.0:
                pause = asyncio.ensure_future(asyncio.sleep(wait))
                closed = asyncio.ensure_future(connection.wait_closed())
                try:
                    await asyncio.wait((pause, closed), return_when=asyncio.FIRST_COMPLETED)
                    gone = closed.done() and not pause.done()
                finally:
                    pause.cancel()
                    closed.cancel()
                if gone:  # what it sent is dropped (recv raises once it is read out)
                    continue
            message = gate(message)
            if message is not None:
                return message

    return recv_throttled


@contextmanager
def guarded_websockets(policy: AccessPolicy) -> Iterator[list[Any]]:
    """While the context lasts, websockets servers are created with ``policy`` in front of
    their ``process_request`` (then the sandbox's page, then viser's own): create the
    :class:`viser.ViserServer` inside it. Yields the list of the servers created."""
    with compat.websockets_serve_hook(
            lambda process_request: policy.wrap(page_handler(process_request))) as served:
        yield served


_LISTENING_FDS: set[int] = set()
"""The file descriptors of this process's listening sockets (see :func:`keep_listening_private`)."""


def _close_listening_in_child() -> None:
    for fd in tuple(_LISTENING_FDS):
        with contextlib.suppress(OSError):
            os.close(fd)
    _LISTENING_FDS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_listening_in_child)


def keep_listening_private(served: list[Any]) -> list[int]:
    """No child process keeps the server's port: a child forked from the server without
    exec (viser's share code forked its tunnel process that way) closes its copies of the
    listening sockets at once, else it would hold the port after the server is gone (a
    restart on that port then failed). Children that exec (the compute workers, anything
    started by ``subprocess``) never get them: Python's sockets are not inheritable.
    ``served``: what :func:`guarded_websockets` yielded; returns the descriptors, to give
    to :func:`forget_listening` once the server is stopped (their numbers are reused)."""
    fds: list[int] = []
    for made in served:
        try:
            socks = made.server.sockets
        except AttributeError:  # a port viser could not bind: no server was made
            continue
        for sock in socks:
            os.set_inheritable(sock.fileno(), False)  # (asyncio's are already)
            fds.append(sock.fileno())
    _LISTENING_FDS.update(fds)
    return fds


def forget_listening(fds: list[int]) -> None:
    _LISTENING_FDS.difference_update(fds)


def disable_share_tunnel(server: viser.ViserServer) -> None:
    """No share tunnel, whatever a client sends: viser's handlers for ShareUrlRequest and
    ShareUrlDisconnect are removed (a request is logged and ignored) and the server's
    ``request_share_url`` refuses."""

    def refuse(client_id: int, _message: object) -> None:
        log.warning("qh-sandbox: ignored a share-tunnel request from client %s", client_id)

    compat.replace_share_handlers(server, refuse)

    def request_share_url(*_args: object, **_kwargs: object) -> None:
        raise RuntimeError("qh-sandbox never opens viser's share tunnel")

    server.request_share_url = request_share_url  # type: ignore[method-assign]
