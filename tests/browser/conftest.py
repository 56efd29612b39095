"""Real-browser fixtures: Debian's chromium through Playwright, the sandbox in-process.

Chromium missing: the tests fail when ``CI`` is set and are skipped otherwise. Never run
``playwright install`` (nothing can be downloaded here); the system chromium is used.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from app.sandbox.selection import Target
from tests.browser.helpers import pick_option
from tests.waiting import wait_for

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
VIEWPORT = {"width": 880, "height": 540}
"""Small: headless chromium renders WebGL in software."""


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing: the browser tests need Debian's chromium")
        pytest.skip(f"{CHROMIUM} is missing (set CI to make this a failure)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        # launch() gives every run a fresh temporary profile (user-data-dir)
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                              headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def make_server() -> Iterator[Callable[..., Any]]:
    """Start sandbox servers on free ports (127.0.0.1); all stopped at teardown."""
    from app.sandbox.server import SandboxServer

    servers: list[SandboxServer] = []

    def start(**kwargs: Any) -> SandboxServer:
        srv = SandboxServer(host="127.0.0.1", port=0, **kwargs)
        servers.append(srv)
        return srv

    yield start
    for srv in servers:
        srv.stop()


@pytest.fixture(scope="module")
def context(browser: Any) -> Iterator[Any]:
    ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)
    ctx.set_default_timeout(60000)  # a busy 2-core machine renders WebGL slowly
    try:
        yield ctx
    finally:
        ctx.close()


@pytest.fixture(scope="module")
def small_context(browser: Any) -> Iterator[Any]:
    """For the extra tabs of the classroom tests: every open tab renders continuously in
    software, so they get a tiny viewport to leave the CPU to the tab under test."""
    ctx = browser.new_context(viewport={"width": 420, "height": 300}, device_scale_factor=1)
    ctx.set_default_timeout(60000)
    try:
        yield ctx
    finally:
        ctx.close()


def open_sandbox(context: Any, server: Any) -> tuple[Any, Any]:
    """A new tab on the server; returns (page, its sandbox) once the field is drawn."""
    before = set(server.server.get_clients())
    page = context.new_page()
    page.goto(server.url)
    new = wait_for(lambda: sorted(set(server.server.get_clients()) - before),
                   what="the tab to connect")
    cid = new[0]  # client ids start at 0: never test them for truth
    sb = wait_for(lambda: server.sandbox_for(cid), what="the sandbox")
    wait_for(lambda: sb.loop.stats.updates > 0, what="the first field update")
    page.wait_for_selector("canvas[data-engine]", state="attached", timeout=60000)
    settle(page)
    dismiss_notifications(page)
    return page, sb


def settle(page: Any, seconds: float = 1.5) -> None:
    """Let software WebGL draw a few frames."""
    page.wait_for_timeout(int(seconds * 1000))


def dismiss_notifications(page: Any) -> None:
    """Hide the 'software WebGL rendering' notice (an artefact of headless chromium) so it
    does not cover the canvas in pixel tests and the screenshot; the sandbox's own
    notifications (messages) stay."""
    page.evaluate("""() => {
      const hide = () => document.querySelectorAll('.mantine-Notification-root').forEach(n => {
        if (/WebGL|software|hardware acceleration/i.test(n.textContent || '')) {
          n.style.display = 'none';
        }
      });
      hide();
      new MutationObserver(hide).observe(document.body, {childList: true, subtree: true});
    }""")
    page.wait_for_timeout(200)


def canvas_pixels(page: Any) -> np.ndarray:
    """The 3D view (canvas region of a screenshot) as (H, W, 3) uint8."""
    from PIL import Image

    box = page.locator("canvas[data-engine]").bounding_box()
    png = page.screenshot(clip=box)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def coloured_fraction(img: np.ndarray) -> float:
    """Fraction of pixels that are clearly coloured (not the white/grey background)."""
    rgb = img.astype(np.int16)
    sat = rgb.max(axis=-1) - rgb.min(axis=-1)
    return float((sat > 40).mean())


def project(cam: Any, point: tuple[float, float, float], box: dict[str, float]
            ) -> tuple[float, float]:
    """Screen pixel of a world point for a viser camera (position, look_at, up, fov)."""
    pos = np.asarray(cam.position, dtype=float)
    fwd = np.asarray(cam.look_at, dtype=float) - pos
    fwd /= np.linalg.norm(fwd)
    up = np.asarray(cam.up_direction, dtype=float)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, fwd)
    d = np.asarray(point, dtype=float) - pos
    xc, yc, zc = d @ right, d @ true_up, d @ fwd
    t = math.tan(cam.fov / 2)
    aspect = box["width"] / box["height"]
    ndc_x = xc / (zc * t * aspect)
    ndc_y = yc / (zc * t)
    return (box["x"] + (ndc_x + 1) / 2 * box["width"],
            box["y"] + (1 - ndc_y) / 2 * box["height"])


def grab_obstacle_gizmo(server: Any, page: Any, sb: Any, index: int = 1
                        ) -> tuple[float, float]:
    """A steep view of the obstacles, obstacle ``index`` selected with a click on it (only
    the selected object has a gizmo): the page point of its gizmo's y arrow."""
    cam = server.server.get_clients()[min(server.sandboxes)].camera
    cam.position = (0.0, -1.2, 3.2)  # position first: it drags look_at along
    cam.look_at = (0.0, -0.2, 0.0)
    wait_for(lambda: abs(cam.look_at[1] + 0.2) < 1e-6 and abs(cam.position[2] - 3.2) < 1e-6,
             what="the camera")
    settle(page)
    box = page.locator("canvas[data-engine]").bounding_box()
    node = sb.loop.layers.objects.nodes.handles[f"/objects/obstacle_{index}"]
    page.mouse.click(*project(cam, tuple(node.position), box))
    wait_for(lambda: sb.state.target == Target.obstacle(index)
             and Target.obstacle(index) in sb.loop.layers.gizmos.handles,
             what=f"obstacle {index} selected")
    settle(page)
    start = np.asarray(sb.loop.layers.gizmos.handles[Target.obstacle(index)].position, dtype=float)
    scale = 0.12 * sb.state.scene.extent  # the gizmo's size
    return project(cam, tuple(start + np.array([0.0, 0.6 * scale, 0.0])), box)


def drag_up(page: Any, grab: tuple[float, float], each: Callable[[], None] | None = None,
            before_release: Callable[[], None] | None = None, steps: int = 10) -> None:
    """A real mouse drag from ``grab``, 6 px up per step every 80 ms; ``each`` runs after
    every step, ``before_release`` with the button still down."""
    page.mouse.move(*grab)
    page.mouse.down()
    for k in range(1, steps + 1):
        page.mouse.move(grab[0], grab[1] - 6 * k)
        page.wait_for_timeout(80)
        if each is not None:
            each()
    if before_release is not None:
        before_release()
    page.mouse.up()


@pytest.fixture(scope="session")
def ui() -> SimpleNamespace:
    """The helpers above, for the test modules (tests/ is not a package)."""
    return SimpleNamespace(
        open_sandbox=open_sandbox, settle=settle, canvas_pixels=canvas_pixels,
        coloured_fraction=coloured_fraction, project=project, wait_for=wait_for,
        dismiss_notifications=dismiss_notifications, grab_obstacle_gizmo=grab_obstacle_gizmo,
        drag_up=drag_up, pick_option=pick_option,
    )


REBIND_HOST = "rebind.test"
"""A name the ``rebind_browser`` resolves to 127.0.0.1 (as a DNS-rebinding attacker's
name would resolve once the attacker switched its DNS answer)."""


@pytest.fixture(scope="module")
def rebind_browser(browser: Any) -> Iterator[Any]:
    """A second chromium (same Playwright, the standard args) in which ``rebind.test``
    resolves to 127.0.0.1: a DNS-rebinding attacker's page, as the browser sees it."""
    b = browser.browser_type.launch(
        executable_path=str(CHROMIUM), headless=True,
        args=[*CHROMIUM_ARGS, f"--host-resolver-rules=MAP {REBIND_HOST} 127.0.0.1"])
    try:
        yield b
    finally:
        b.close()
