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
  a client flooding the server slows itself, not the other tabs.
* :func:`disable_share_tunnel` removes viser's share handlers and replaces
  ``request_share_url``: no client message, button or option opens an outbound
  connection.

viser builds its websockets server inside its constructor, with no hook for
``process_request``; :func:`guarded_websockets` wraps ``websockets.asyncio.server.serve``
for the duration of that constructor only (under a lock), which is where viser calls it.
The same hook serves the sandbox's own version of the page (:mod:`app.sandbox.page`).
"""

from __future__ import annotations

import asyncio
import http
import ipaddress
import logging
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

from app.sandbox.page import page_handler

__all__ = [
    "MAX_INCOMING_MESSAGE_BYTES",
    "AccessPolicy",
    "disable_share_tunnel",
    "guarded_websockets",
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

    @classmethod
    def from_allow_origin(cls, entries: tuple[str, ...] = ()) -> AccessPolicy:
        origins, hosts = parse_allowed(entries)
        return cls(allowed_origins=origins, allowed_hosts=hosts)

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

        def process_request(connection: ServerConnection, request: Request) -> Response | None:
            reason = self.refusal(request.headers, connection.local_address)
            if reason is not None:
                self.refusals.append(reason)
                del self.refusals[:-20]
                log.warning("qh-sandbox: refused a request: %s", reason)
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"Forbidden: {reason}\n")
            if (request.headers.get("Upgrade") or "").lower() == "websocket":
                connection.protocol.max_message_size = MAX_INCOMING_MESSAGE_BYTES
                connection.recv = _throttled(  # type: ignore[method-assign]
                    connection.recv, lambda raw: raw if self.gate is None else self.gate(raw))
            return None if inner is None else inner(connection, request)

        return process_request


MESSAGES_PER_S = 300.0
"""Sustained rate of messages a client may send (a browser sends camera reports, drags
and slider moves at well under 150/s); a faster client is read more slowly."""
MESSAGE_BURST = 600
"""Messages a client may send at once before the rate applies."""


def _throttled(recv: Callable[..., Any],
               gate: Callable[[Any], Any] = lambda raw: raw) -> Callable[..., Any]:
    """A connection's ``recv`` behind a token bucket: beyond :data:`MESSAGES_PER_S` the
    server waits before reading that connection's next message, so a flooding client is
    slowed by TCP back-pressure while every other connection is read as usual. Each
    message then passes ``gate`` (a dropped one counts against the bucket all the same)."""
    tokens = float(MESSAGE_BURST)
    last = time.monotonic()

    async def recv_throttled(*args: Any, **kwargs: Any) -> Any:
        nonlocal tokens, last
        while True:
            message = await recv(*args, **kwargs)
            now = time.monotonic()
            tokens = min(float(MESSAGE_BURST), tokens + (now - last) * MESSAGES_PER_S)
            last = now
            if tokens < 1.0:
                await asyncio.sleep((1.0 - tokens) / MESSAGES_PER_S)
                tokens, last = 1.0, time.monotonic()
            tokens -= 1.0
            message = gate(message)
            if message is not None:
                return message

    return recv_throttled


_SERVE_PATCH = threading.Lock()
"""Serialises :func:`guarded_websockets`: the patch below is process-wide while it lasts."""


@contextmanager
def guarded_websockets(policy: AccessPolicy) -> Iterator[None]:
    """While the context lasts, websockets servers are created with ``policy`` in front of
    their ``process_request`` (viser creates its server inside its constructor)."""
    import websockets.asyncio.server as wss

    original = wss.serve

    def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        # the policy first, then the sandbox's page (app.sandbox.page), then viser's
        return original(*args, process_request=policy.wrap(page_handler(process_request)),
                        **kwargs)

    with _SERVE_PATCH:
        wss.serve = serve  # type: ignore[misc,assignment]
        try:
            yield
        finally:
            wss.serve = original  # type: ignore[misc]


def disable_share_tunnel(server: viser.ViserServer) -> None:
    """No share tunnel, whatever a client sends: viser's handlers for ShareUrlRequest and
    ShareUrlDisconnect are removed (a request is logged and ignored) and the server's
    ``request_share_url`` refuses."""
    from viser import _messages

    ws = server._websock_server
    for message_cls in (_messages.ShareUrlRequest, _messages.ShareUrlDisconnect):
        if message_cls in ws._incoming_handlers:
            ws.unregister_handler(message_cls)

    def refuse(client_id: int, _message: object) -> None:
        log.warning("qh-sandbox: ignored a share-tunnel request from client %s", client_id)

    ws.register_handler(_messages.ShareUrlRequest, refuse)

    def request_share_url(*_args: object, **_kwargs: object) -> None:
        raise RuntimeError("qh-sandbox never opens viser's share tunnel")

    server.request_share_url = request_share_url  # type: ignore[method-assign]
