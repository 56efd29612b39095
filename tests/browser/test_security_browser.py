"""The sandbox's defences attacked from a real browser (issue 8, items 3 and 4).

* Websockets: a page from another origin (another local port) cannot open the sandbox's
  websocket, and a DNS-rebinding name that resolves to 127.0.0.1 gets a 403, not the app.
* Scene text: descriptions, names and error messages carrying HTML (script, iframe, style,
  img, meta refresh), markdown images and ``javascript:`` links are uploaded through the
  page's upload button, as a user would, and nothing of them acts, here or in a second
  tab of a ``--shared`` server; the shipped descriptions still render their markdown.
* Uploads: a 50 MB file through the button is refused without the server buffering it.

Two payload cases (``escapedimage``, ``escapedlinks``, see :func:`bypasses`) fail with
``app/sandbox/safe_text.py`` as it is: they show holes in it, not in the tests.

Each test says what it would see without the protection it checks. One server and one
tab serve the single-tab tests in order (page loads are the slow part under software
WebGL); the attack pages load no WebGL at all. No timed assertions: waits are generous.
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

import pytest
import viser
from playwright.sync_api import Error as PlaywrightError

from app.sandbox import viser_compat as compat

pytestmark = pytest.mark.browser

REBIND_HOST = "rebind.test"
"""conftest's ``rebind_browser`` resolves this name to 127.0.0.1."""
SMALL = {"width": 420, "height": 300}
PROTOCOL = f"viser-v{viser.__version__}"
"""The websocket subprotocol viser's own client asks for."""

RECORD_WS = """([url, proto]) => {
  const r = window.__ws = {open: false, error: false, closed: false, code: null};
  const ws = new WebSocket(url, proto);
  ws.onopen = () => { r.open = true; };
  ws.onerror = () => { r.error = true; };
  ws.onclose = (e) => { r.closed = true; r.code = e.code; };
}"""
"""Open a websocket and record what happens to it in ``window.__ws``."""
WS_SETTLED = "() => window.__ws && (window.__ws.open || window.__ws.closed)"

ATTACK_PAGE = f"""<!doctype html>
<html><head><meta charset="utf-8"><title>another origin</title></head><body>
<p>A page from another origin that tries the sandbox's websocket.</p>
<script>
const q = new URLSearchParams(location.search);
({RECORD_WS})([q.get("url"), q.get("proto")]);
</script></body></html>
"""


class Recorder:
    """A tiny http.server on another local port (so another origin): serves the attack
    page at ``/attack`` and records the path of every request it gets (beacons too)."""

    def __init__(self) -> None:
        self.paths: list[str] = []
        recorder = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                recorder.paths.append(self.path)
                if self.path.startswith("/attack"):
                    body, status, kind = ATTACK_PAGE.encode(), 200, "text/html; charset=utf-8"
                else:
                    body, status, kind = b"not here\n", 404, "text/plain"
                self.send_response(status)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *_args: Any) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = int(self.httpd.server_address[1])
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def forget(self) -> None:
        """Start a new record (an earlier test's leak must not fail the next one)."""
        self.paths.clear()

    def hits(self, *words: str) -> list[str]:
        """Requests whose path contains any of ``words``."""
        return [p for p in list(self.paths) if any(w in p for w in words)]

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture(scope="module")
def recorder() -> Iterator[Recorder]:
    r = Recorder()
    try:
        yield r
    finally:
        r.close()


@pytest.fixture(scope="module")
def tab(context: Any, make_server: Any, ui: Any) -> tuple[Any, Any, Any]:
    """(server, page, sandbox): the sandbox's own page, one sandbox per tab."""
    srv = make_server()
    page, sb = ui.open_sandbox(context, srv)
    return srv, page, sb


def _client_id(srv: Any, sb: Any) -> int:
    return next(cid for cid, box in srv.sandboxes.items() if box is sb)


# -- 1. same-origin websockets, DNS rebinding ------------------------------------------------

def test_websocket_from_another_origin_is_refused(tab: Any, recorder: Recorder,
                                                  small_context: Any, ui: Any) -> None:
    """Without the Origin check (viser 1.1 accepts any origin) the attack page's socket
    opens (``open`` true, no close) and the server makes it a sandbox of its own."""
    srv, _, sb = tab
    assert sb in srv.sandboxes.values()  # the sandbox's own page connected: a sandbox
    sandboxes, clients = dict(srv.sandboxes), set(srv.server.get_clients())
    page = small_context.new_page()
    try:
        query = urlencode({"url": f"ws://127.0.0.1:{srv.port}", "proto": PROTOCOL})
        page.goto(recorder.url(f"/attack?{query}"))
        page.wait_for_function(WS_SETTLED)
        ui.settle(page, 1.0)  # a late open would show here
        ws = page.evaluate("window.__ws")
        assert not ws["open"], ws
        assert ws["error"] and ws["closed"] and ws["code"] == 1006, ws
        assert dict(srv.sandboxes) == sandboxes
        assert set(srv.server.get_clients()) == clients
        assert any("another origin" in r and f":{recorder.port}" in r
                   for r in srv.policy.refusals), srv.policy.refusals
    finally:
        page.close()


def test_dns_rebinding_name_gets_403_and_no_sandbox(tab: Any, rebind_browser: Any,
                                                    ui: Any) -> None:
    """``rebind.test`` resolves to 127.0.0.1, as an attacker's name does once its DNS
    answer switched: the page's origin is then the sandbox's host and port, so the Origin
    check alone lets it in. Without the Host check the page would be viser's (200), its
    same-origin ``fetch('/')`` would read it and its websocket would open a sandbox."""
    srv, _, _ = tab
    sandboxes, clients = dict(srv.sandboxes), set(srv.server.get_clients())
    ctx = rebind_browser.new_context(viewport=SMALL)
    ctx.set_default_timeout(60000)
    try:
        page = ctx.new_page()
        response = page.goto(f"http://{REBIND_HOST}:{srv.port}/")
        assert response is not None and response.status == 403
        body = page.inner_text("body")
        assert "Forbidden" in body and REBIND_HOST in body, body
        # the attacker's script, now same-origin with the sandbox, tries what rebinding is for
        assert page.evaluate("() => fetch('/').then(r => r.status)") == 403
        page.evaluate(RECORD_WS, [f"ws://{REBIND_HOST}:{srv.port}", PROTOCOL])
        page.wait_for_function(WS_SETTLED)
        ui.settle(page, 1.0)
        ws = page.evaluate("window.__ws")
        assert not ws["open"] and ws["closed"], ws
        assert dict(srv.sandboxes) == sandboxes
        assert set(srv.server.get_clients()) == clients
        assert any(REBIND_HOST in r for r in srv.policy.refusals), srv.policy.refusals
    finally:
        ctx.close()


# -- 3. the shipped descriptions keep their markdown (before any upload replaces it) ---------

def _description(page: Any, heading: str) -> Any:
    """The description box: the markdown element whose heading is the scene's name."""
    return page.locator("h3", has_text=heading).first.locator("xpath=..")


def test_shipped_description_renders_its_markdown(tab: Any) -> None:
    """The escaping must not flatten real markdown: were descriptions shown as plain text
    (``plain_text``), the page would read ``**0.2 m apart**`` with no bold and no list."""
    _, page, sb = tab
    page.get_by_role("tab", name="Scene").click(force=True)
    box = _description(page, sb.state.scene.name)
    box.wait_for()
    bold = box.locator("strong, b").filter(has_text="0.2 m apart")
    assert bold.count() >= 1
    want = sb.state.scene.description.count("\n* ")  # its bullet list, as written
    assert want >= 3 and box.locator("li").count() == want
    assert "**" not in box.inner_text()


# -- 2. markdown without HTML -------------------------------------------------------------

NOTHING_ACTED = """() => ({
  pwned: window.__pwned === undefined ? null : window.__pwned,
  scripts: [...document.scripts].filter(s => s.textContent.includes('__pwned')).length,
  iframes: document.querySelectorAll('iframe[srcdoc]').length,
  styles: [...document.querySelectorAll('style')]
            .filter(s => s.textContent.includes('body{display:none}')).length,
  images: [...document.images].filter(i => /beacon/.test(i.src)).length,
  metas: document.querySelectorAll('meta[http-equiv]').length,
  bodyDisplay: getComputedStyle(document.body).display,
})"""
"""What a payload would leave behind in the page had it acted."""


def assert_nothing_acted(page: Any, recorder: Recorder, url: str) -> None:
    assert recorder.hits("beacon", "away") == [], "the page requested these"
    assert page.url.split("#")[0].rstrip("/") == url.rstrip("/"), "the tab went away"
    got = page.evaluate(NOTHING_ACTED)
    assert got == {"pwned": None, "scripts": 0, "iframes": 0, "styles": 0, "images": 0,
                   "metas": 0, "bodyDisplay": "block"}, got
    # the panel and the 3D view are still there
    assert page.get_by_role("button", name="Upload scene (.toml/.json)").is_visible()
    assert page.locator("canvas[data-engine]").is_visible()


def scene_toml(name: str, description: str) -> str:
    """A small scene; JSON string literals are valid TOML basic strings."""
    return (f"name = {json.dumps(name)}\ndescription = {json.dumps(description)}\n"
            "bounds = [[-1.0, -1.0], [1.0, 1.0]]\n\n"
            "[[obstacles]]\nposition = [0.3, 0.0]\nq = 0.5\n")


def upload(page: Any, path: Path) -> None:
    """Through the panel's upload button (its file input), as a user picks a file."""
    page.get_by_role("tab", name="Scene").click(force=True)
    page.locator('input[type="file"]').first.set_input_files(str(path))


def payloads(port: int) -> dict[str, tuple[str, str]]:
    """case -> (scene name, description). Each description starts with a marker."""
    beacon = f"http://127.0.0.1:{port}"
    return {
        "script": ("Payload scene script", "Payload script: <script>window.__pwned=1</script>"),
        "iframe": ('Iframe <iframe srcdoc="<script>parent.__pwned=2</script>">',
                   'Payload iframe: <iframe srcdoc="<script>parent.__pwned=2</script>">'),
        "style": ("Payload scene style", "Payload style: <style>body{display:none}</style>"),
        "img": ("Payload scene img", f'Payload img: <img src="{beacon}/beacon.png">'),
        "mdimage": ("Payload scene mdimage", f"Payload mdimage: ![x]({beacon}/beacon2.png)"),
        "meta": ("Payload scene meta", 'Payload meta: <meta http-equiv="refresh" '
                 f'content="0;url={beacon}/away">'),
        "jslink": ("Payload scene jslink", "Payload jslink: [click](javascript:window.__pwned=3)"),
    }


def bypasses(port: int) -> dict[str, tuple[str, str]]:
    r"""The same attacks written with markdown backslash escapes (found with these tests).

    * ``\![x](url)``: ``untrusted_markdown`` puts its backslash before the ``!``, the
      file's backslash before it turns the pair into an escaped backslash, and the ``!``
      starts an image again: the browser loads ``url`` by itself.
    * ``[x](data\:...)``, ``[x](javascript\:...)``: the scheme check sees ``data\:``
      (no scheme), markdown then drops the backslash and the href is ``data:...``
      (viser lets data: URLs through) or ``javascript:...`` (react-markdown empties it).
    """
    beacon = f"http://127.0.0.1:{port}"
    return {
        "escapedimage": ("Payload scene escapedimage",
                         f"Payload escapedimage: \\![x]({beacon}/beacon3.png)"),
        "escapedlinks": ("Payload scene escapedlinks",
                         "Payload escapedlinks: [dlink](data\\:text/html,hello) and "
                         "[jlink](javascript\\:window.__pwned=5)"),
    }


LITERAL = {"script", "iframe", "style", "img", "meta"}
"""Cases whose payload must read literally in the page (HTML shown as text)."""


SAFE_HREF = ("#", "http://", "https://", "mailto:")
"""What ``untrusted_markdown`` leaves of a link destination."""


def check_link(page: Any, link: Any) -> None:
    """A link from a file: its href is one ``untrusted_markdown`` allows (checked before
    the click, so a bad one does not take the tab away), and clicking it runs nothing,
    navigates nowhere and does not reload the page."""
    href = link.get_attribute("href") or ""
    assert href.startswith(SAFE_HREF), f"href {href!r}"
    url = page.url.split("#")[0]
    page.evaluate("window.__same_page = 1")
    link.click(force=True)
    page.wait_for_timeout(1500)
    assert page.url.split("#")[0] == url
    assert page.evaluate("[window.__pwned ?? null, window.__same_page ?? null]") == [None, 1]


def check_payload(page: Any, case: str, name: str, description: str) -> None:
    """The payload's own signs that it did not act and reads as text (the common signs
    are :func:`assert_nothing_acted`'s)."""
    para = page.get_by_text(f"Payload {case}:").first
    if case in LITERAL:
        # e.g. the page shows "<script>window.__pwned=1</script>" as text
        assert description in para.inner_text()
    if case == "iframe":
        assert name in _description(page, "Iframe").locator("h3").inner_text()
    if case in ("mdimage", "escapedimage"):
        # the image became a link: its URL loads only if someone clicks it
        assert para.locator('a[href*="/beacon"]').count() == 1
    if case == "jslink":
        check_link(page, para.get_by_role("link", name="click"))
    if case == "escapedlinks":
        links = [para.get_by_role("link", name=text) for text in ("dlink", "jlink")]
        hrefs = [link.get_attribute("href") or "" for link in links]
        assert all(h.startswith(SAFE_HREF) for h in hrefs), f"hrefs {hrefs}"
        for link in links:
            check_link(page, link)


def wait_rendered(page: Any, marker: str) -> None:
    """Until the page holds ``marker`` (hidden or not). A payload that acted may have
    hidden the page or taken the tab away: then the checks that follow say what acted."""
    with contextlib.suppress(PlaywrightError):
        page.wait_for_function("t => document.body && document.body.textContent.includes(t)",
                               arg=marker, timeout=30000)


CASES = ["script", "iframe", "style", "img", "mdimage", "meta", "jslink",
         "escapedimage", "escapedlinks"]


@pytest.mark.parametrize("case", CASES)
def test_uploaded_description_html_does_not_act(tab: Any, recorder: Recorder, ui: Any,
                                                tmp_path: Path, case: str) -> None:
    """Without ``untrusted_markdown`` (viser renders raw HTML unsanitised): the iframe's
    script sets ``__pwned`` = 2 in the page, the <style> hides the whole page, both
    <img> and <meta refresh> hit the recorder (the refresh also navigates the tab away),
    and the <script> element sits in the DOM (React 19 does not run it, but the
    description no longer reads as text). The ``javascript:`` link: react-markdown's own
    URL filter empties it (``href=""``), and clicking that reloads the page (the tab's
    sandbox is torn down); ``untrusted_markdown`` makes it ``#``, which goes nowhere.
    The two ``escaped`` cases fail with ``untrusted_markdown`` as it is (see
    :func:`bypasses`): a real <img> loads beacon3.png, and the links keep
    ``href="data:text/html,hello"`` and get ``href=""``."""
    srv, page, sb = tab
    name, description = {**payloads(recorder.port), **bypasses(recorder.port)}[case]
    path = tmp_path / f"payload_{case}.toml"
    path.write_text(scene_toml(name, description))
    recorder.forget()
    upload(page, path)
    ui.wait_for(lambda: sb.state.scene.name == name, what="the uploaded scene")
    wait_rendered(page, f"Payload {case}:")
    ui.settle(page, 1.5)  # an image would load, a frame run, a refresh fire meanwhile
    assert_nothing_acted(page, recorder, srv.url)
    page.get_by_text(f"Loaded payload_{case}.toml.").first.wait_for()
    check_payload(page, case, name, description)


def test_unknown_key_named_like_an_iframe_is_refused_as_text(tab: Any, recorder: Recorder,
                                                            ui: Any, tmp_path: Path) -> None:
    """The rejection message quotes the key. Without ``plain_text`` on messages the
    quoted key would be an iframe whose script sets ``__pwned`` = 4."""
    srv, page, sb = tab
    key = "<iframe srcdoc='<script>parent.__pwned=4</script>'>"
    path = tmp_path / "evil_key.toml"
    path.write_text(scene_toml("Evil key", "A scene with a strange key.")
                    .replace("bounds", f"{json.dumps(key)} = 1\nbounds", 1))
    before = sb.state.scene
    recorder.forget()
    upload(page, path)
    ui.wait_for(lambda: "unknown key" in sb.state.message, what="the rejection")
    wait_rendered(page, "unknown key")
    ui.settle(page, 1.5)
    assert_nothing_acted(page, recorder, srv.url)
    assert sb.state.scene is before
    shown = page.get_by_text("unknown key", exact=False).first
    text = shown.inner_text()
    assert "Upload rejected: evil_key.toml" in text and key in text, text


# -- 4. upload limits -----------------------------------------------------------------------

def _vm_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/self/status")


def _reset_peak_rss() -> None:
    """Start VmHWM afresh from the current RSS (Linux >= 4.0): the peak of earlier tests
    must not hide a new one. Where that is not allowed, the old peak stays the base."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def test_50_mb_upload_is_refused_unbuffered(tab: Any, ui: Any, tmp_path: Path) -> None:
    """Without ``limit_uploads`` viser buffers all 96 parts (50 MB) and joins them
    (another 50 MB) before ``load_upload`` refuses the size: the same message shows, but
    the server's peak RSS grows by about 100 MB."""
    srv, page, sb = tab
    client = srv.server.get_clients()[_client_id(srv, sb)]
    upload_uuid = compat.element_id(sb.gui.upload)
    starts: list[Any] = []
    parts: set[int] = set()

    # run after viser's and limit_uploads' handlers (registered later): count what arrived
    def on_start(_cid: int, msg: compat.FileTransferStartUpload) -> None:
        if msg.source_component_uuid == upload_uuid:
            starts.append(msg)

    def on_part(_cid: int, msg: compat.FileTransferPart) -> None:
        if starts and msg.transfer_uuid == starts[-1].transfer_uuid:
            parts.add(msg.part_index)

    undo = [compat.on_upload_start(client.gui, on_start),
            compat.on_upload_part(client.gui, on_part)]
    try:
        huge = tmp_path / "huge.toml"
        with huge.open("wb") as f:
            f.truncate(50_000_000)  # sparse: the test itself never holds 50 MB
        scene_before = sb.state.scene
        _reset_peak_rss()
        base_kib = _vm_kib("VmHWM")
        upload(page, huge)
        page.get_by_text("over the 1.0 MB limit", exact=False).first.wait_for(timeout=120000)
        ui.wait_for(lambda: starts, what="the upload to announce itself")
        n_parts = starts[-1].part_count
        assert n_parts == 96
        # the browser sends every part anyway: wait until the server has read them all
        ui.wait_for(lambda: len(parts) == n_parts, timeout=180.0, what="all 96 parts read")
        peak_mib = (_vm_kib("VmHWM") - base_kib) / 1024
        assert peak_mib < 30, f"the server's peak RSS grew by {peak_mib:.0f} MiB"
        assert compat.unfinished_uploads(client.gui) == {}
        assert sb.state.scene is scene_before
        text = page.get_by_text("over the 1.0 MB limit", exact=False).first.inner_text()
        assert "huge.toml" in text and "current scene is kept" in text, text
    finally:
        for remove in undo:
            remove()
    page.close()  # the last single-tab test: free the CPU for the shared server
    ui.wait_for(lambda: sb.state.closed, what="the tab's sandbox to be torn down")


# -- 2 (continued). --shared: what one tab uploads, the others show ------------------------

def test_shared_payload_does_not_act_in_another_tab(small_context: Any, make_server: Any,
                                                    recorder: Recorder, ui: Any,
                                                    tmp_path: Path) -> None:
    """One tab uploads a scene carrying every payload; a second tab shows it. Without
    ``untrusted_markdown`` the second tab runs the iframe (``__pwned`` = 2), hides itself
    (<style>), loads both beacons and follows the refresh away, as does the first."""
    srv = make_server(shared=True)
    page1, sb = ui.open_sandbox(small_context, srv)
    page2, sb2 = ui.open_sandbox(small_context, srv)
    assert sb2 is sb
    cases = payloads(recorder.port)
    name = cases["iframe"][0]
    description = "\n\n".join(d for _, d in cases.values())
    path = tmp_path / "all_payloads.toml"
    path.write_text(scene_toml(name, description))
    try:
        recorder.forget()
        upload(page1, path)
        ui.wait_for(lambda: sb.state.scene.name == name, what="the uploaded scene")
        for page in (page2, page1):
            page.get_by_role("tab", name="Scene").click(force=True)
            wait_rendered(page, "Payload jslink:")
        ui.settle(page2, 1.5)
        for page in (page2, page1):
            assert_nothing_acted(page, recorder, srv.url)
        for case, (case_name, case_description) in cases.items():
            check_payload(page2, case, name if case == "iframe" else case_name,
                          case_description)
        assert_nothing_acted(page2, recorder, srv.url)
    finally:
        page1.close()
        page2.close()
