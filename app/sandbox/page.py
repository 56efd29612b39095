"""What the sandbox's page gets on top of viser's client: a keyboard guard and the key.

viser serves one built page (``index.html``). Two things a classroom needs cannot be done
from the server's Python API, so the server serves that page with a small script of its
own in front (:data:`PAGE_SCRIPT`):

* **Keys act on the panel only.** viser's camera listens to the arrow keys (and W/A/S/D/
  Q/E) on the whole document and ignores only input, textarea and select elements: with a
  slider thumb (a div with role=slider) focused, ArrowRight moved k_t *and* turned the view.
  The script stops every key event that starts inside the page's widgets from bubbling up
  to the document; keys typed while the 3D view (or nothing) has the focus still move the
  camera.
* **The key in the view.** The panel holds the key's HTML in a hidden element
  (``.qh-key-source``, written by the server: numbers and fixed words only, never text
  from files or users); the script mirrors it into a box over the 3D view's corner, so
  the key stays on screen whichever tab is open and wherever the camera looks.
"""

from __future__ import annotations

import gzip
import http
from collections.abc import Callable
from typing import Any

from websockets.asyncio.server import ServerConnection
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from app.sandbox import viser_compat as compat

__all__ = ["PAGE_SCRIPT", "page_handler", "patched_index"]

PAGE_SCRIPT = r"""
(function () {
  // 1. Keys typed into the panel act on the panel only.
  function isView(t) {
    if (!t || t === document || t === document.body || t === document.documentElement) return true;
    if (t.tagName === "CANVAS") return true;
    var canvas = document.querySelector("canvas");
    return !!(canvas && t.contains && t.contains(canvas));
  }
  function guard(e) { if (!isView(e.target)) e.stopPropagation(); }
  document.documentElement.addEventListener("keydown", guard);
  document.documentElement.addEventListener("keyup", guard);

  // 2. The key, mirrored from the panel into the corner of the 3D view.
  var box = null, last = null;
  function sync() {
    var src = document.querySelector(".qh-key-source");
    var canvas = document.querySelector("canvas[data-engine]") || document.querySelector("canvas");
    if (!canvas) return;
    var host = canvas.parentElement;
    if (!box || !box.isConnected) {
      box = document.createElement("div");
      box.className = "qh-key";
      box.style.cssText = "position:absolute;left:8px;bottom:8px;z-index:5;pointer-events:none;" +
        "background:rgba(255,255,255,0.88);border-radius:6px;padding:6px 8px;color:#111;" +
        "font:12px/1.35 system-ui,sans-serif;box-shadow:0 1px 4px rgba(0,0,0,0.25);max-width:46%";
      if (getComputedStyle(host).position === "static") host.style.position = "relative";
      host.appendChild(box);
      last = null;
    }
    var html = src ? src.innerHTML : "";
    if (html !== last) { box.innerHTML = html; last = html; }
    box.style.display = html ? "block" : "none";
  }
  var pending = false;
  new MutationObserver(function () {
    if (pending) return;
    pending = true;
    requestAnimationFrame(function () { pending = false; sync(); });
  }).observe(document.documentElement, {subtree: true, childList: true, characterData: true});
  window.addEventListener("load", sync);
})();
"""


def patched_index(original: bytes) -> bytes:
    """viser's page with :data:`PAGE_SCRIPT` first in its head (before viser's own code, so
    its listener is in place before the camera's).

    >>> patched_index(b"<html><head><title>x</title></head></html>").count(b"<script")
    1
    """
    tag = b"<script>" + PAGE_SCRIPT.encode("utf-8") + b"</script>"
    head = original.find(b"<head>")
    if head < 0:
        return tag + original
    cut = head + len(b"<head>")
    return original[:cut] + tag + original[cut:]


def page_handler(inner: Callable[..., Any] | None) -> Callable[..., Any]:
    """A websockets ``process_request`` that serves the patched page for ``/`` and
    ``/index.html`` and leaves everything else (files, the websocket) to ``inner``."""
    cache: dict[bool, bytes] = {}

    def process_request(connection: ServerConnection, request: Request) -> Response | None:
        path = request.path.partition("?")[0]
        if (request.headers.get("Upgrade") or "").lower() != "websocket" and \
                path in ("/", "/index.html"):
            use_gzip = "gzip" in request.headers.get("Accept-Encoding", "")
            if use_gzip not in cache:
                body = patched_index(compat.client_index_path().read_bytes())
                cache[use_gzip] = gzip.compress(body) if use_gzip else body
            payload = cache[use_gzip]
            headers = Headers({"Content-Type": "text/html; charset=utf-8",
                               "Content-Length": str(len(payload)),
                               "Content-Encoding": "gzip" if use_gzip else "identity",
                               "Cache-Control": "no-store"})
            return Response(http.HTTPStatus.OK, "OK", headers, payload)
        return None if inner is None else inner(connection, request)

    return process_request
