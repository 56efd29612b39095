"""app.sandbox.inbound: hand-made websocket messages (wrong types, NaN, absurd cameras)
are refused before viser applies or broadcasts them; real WireClient connections."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest

from app.sandbox.inbound import InboundGate
from app.sandbox.server import SandboxServer
from app.sandbox.wire import WireClient, has_surface
from tests.waiting import wait_for

NAN, INF = float("nan"), float("inf")
CAMERA = {"wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, -3.0, 3.0), "fov": 1.3,
          "near": 0.01, "far": 1000.0, "image_height": 540, "image_width": 880,
          "look_at": (0.0, 0.0, 0.0), "up_direction": (0.0, 0.0, 1.0)}


@pytest.fixture(scope="module")
def server() -> Iterator[SandboxServer]:
    srv = SandboxServer(port=0, workers=0)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def shared() -> Iterator[SandboxServer]:
    srv = SandboxServer(port=0, workers=0, shared=True)
    yield srv
    srv.stop()


def connect(srv: SandboxServer) -> tuple[WireClient, Any]:
    before = set(srv.sandboxes)
    c = WireClient(srv.url)
    c.hello()
    c.until(has_surface)
    c.drain(0.3)
    if srv.shared:
        return c, srv.shared_sandbox
    (cid,) = set(srv.sandboxes) - before
    return c, srv.sandboxes[cid]


WRONG = ["abc", None, [1, 2], {"a": 1}, NAN, INF, 10**18]
WRONG_VECTOR = ["abc", None, [1.0], [NAN, 0.0], [0.0, "x"], {"a": 1}, 5.0]


def test_wrong_typed_values_for_every_control_give_messages_not_tracebacks(
        server: SandboxServer, capfd: pytest.CaptureFixture[str]) -> None:
    c, sb = connect(server)
    try:
        before = sb.state.scene
        controls = [label for label, m in c.gui.items() if m["type"] in (
            "GuiSliderMessage", "GuiNumberMessage", "GuiDropdownMessage",
            "GuiCheckboxMessage", "GuiVector2Message", "GuiButtonGroupMessage",
            "GuiButtonMessage", "GuiUploadButtonMessage")]
        assert len(controls) > 20
        dropped = server.gate.dropped
        for label in controls:
            vector = c.gui[label]["type"] == "GuiVector2Message"
            for v in (WRONG_VECTOR if vector else WRONG):
                c.set_gui(label, v)
        wait_for(lambda: server.gate.dropped >= dropped + len(controls) * 3, what="the refusals")
        c.drain(0.5)
        err = capfd.readouterr().err
        assert "Traceback" not in err, err[-2000:]
        assert sb.state.message.startswith("Ignored ")
        assert sb.state.scene == before  # nothing was applied
        # and the sandbox still takes a good value
        c.set_gui("k_t (vortex)", 0.25)
        wait_for(lambda: sb.state.scene.field.k_t == 0.25, what="k_t = 0.25")
    finally:
        c.close()


def test_only_the_value_of_a_control_can_be_set(server: SandboxServer) -> None:
    c, sb = connect(server)
    try:
        c.send("GuiUpdateMessage", uuid=c.gui_uuid("k_t (vortex)"),
               updates={"value": 1.0, "max": 1e9})
        c.send("GuiUpdateMessage", uuid=c.gui_uuid("Presentation"), updates={"disabled": True})
        wait_for(lambda: "only its value can be set" in sb.state.message, what="the refusal")
        assert sb.gui.k_t.max == 5.0 and not sb.gui.presentation.disabled
        assert sb.state.scene.field.k_t == 0.5
    finally:
        c.close()


def test_an_inspect_index_that_is_no_option_is_refused(server: SandboxServer,
                                                       capfd: pytest.CaptureFixture[str]
                                                       ) -> None:
    c, sb = connect(server)
    try:
        c.set_gui("Point", "-7")
        c.click("Inspect (fly + close-up)")
        wait_for(lambda: "'-7' is not one of its options" in sb.state.message, what="the refusal")
        c.drain(0.5)
        assert sb.state.inspect_index is None or sb.state.inspect_index >= 0
        assert "IndexError" not in capfd.readouterr().err
        assert not sb.state.message.startswith("Internal error")
    finally:
        c.close()


def test_shared_mode_broadcasts_only_validated_values(shared: SandboxServer) -> None:
    """One tab sends a NaN gizmo pose and a slider value beyond the slider's range; the
    other tab (and the shared scene) never see either."""
    a, sb = connect(shared)
    b, _ = connect(shared)
    try:
        gizmos = [n for n in a.nodes if n.startswith("/drag/")]
        assert gizmos, sorted(a.nodes)
        name = gizmos[0]
        before = sb.state.scene
        for pose in ((NAN, 0.0, 0.0), (INF, 1.0, 0.0), (1e300, 0.0, 0.0)):
            a.send("TransformControlsUpdateMessage", name=name, wxyz=(1.0, 0.0, 0.0, 0.0),
                   position=pose)
        a.send("TransformControlsUpdateMessage", name=name, wxyz=(NAN, 0.0, 0.0, 0.0),
               position=(0.0, 0.0, 0.0))
        a.set_gui("k_t (vortex)", 1e6)
        seen: list[dict[str, Any]] = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            with contextlib.suppress(TimeoutError):
                seen += b.recv(timeout=0.3)
        poses = [m for m in seen if m.get("type") in ("SetPositionMessage",
                                                      "SetOrientationMessage")]
        for m in poses:
            vals = m.get("position", m.get("wxyz", ()))
            assert all(math.isfinite(v) and abs(v) < 1e9 for v in vals), m
        k_t_updates = [m["updates"]["value"] for m in seen if m.get("type") == "GuiUpdateMessage"
                       and m.get("uuid") == b.gui_uuid("k_t (vortex)")
                       and "value" in m.get("updates", {})]
        assert k_t_updates and all(v == 5.0 for v in k_t_updates), k_t_updates
        assert sb.state.scene.obstacles == before.obstacles
        wait_for(lambda: sb.state.scene.field.k_t == 5.0, what="k_t clamped to 5")
        handle = next(h for h in sb.loop.layers.gizmos.handles.values())
        assert all(math.isfinite(x) for x in handle.position)
    finally:
        a.close()
        b.close()


def test_absurd_camera_reports_are_dropped(shared: SandboxServer) -> None:
    """fov 0 and image height 0 made every tab's label layout divide by zero."""
    a, sb = connect(shared)
    b, _ = connect(shared)
    try:
        for bad in ({"fov": 0.0}, {"image_height": 0}, {"image_width": 10**6},
                    {"position": (NAN, 0.0, 3.0)}, {"look_at": (0.0, INF, 0.0)},
                    {"near": 5.0, "far": 1.0}, {"up_direction": (0.0, 0.0, 0.0)},
                    {"fov": "wide"}):
            a.send("ViewerCameraMessage", **{**CAMERA, **bad})
        cid = max(shared.server.get_clients())
        sb.state.mark("labels")
        b.drain(1.0)
        a.drain(0.3)
        # every report was dropped: a's camera is still the one its hello reported
        cam_a = shared.server.get_clients()[cid - 1].camera
        assert cam_a.fov == pytest.approx(1.3) and cam_a.image_height == 540
        assert cam_a.image_width == 880  # (its pose is the server's to move: finite)
        assert all(math.isfinite(x) for x in (*cam_a.position, *cam_a.look_at))
        # a scene load lays the labels out for every tab: no internal error anywhere
        b.set_gui("Scene", next(o for o in sb.gui.scene_select.options
                                if o != sb.gui.scene_select.value))
        wait_for(lambda: sb.loop.stats.updates > 0 and not sb.state.has_dirty(),
                 what="the new scene")
        b.drain(0.5)
        assert not sb.state.message.startswith("Internal error"), sb.state.message
        assert cid in shared.server.get_clients()
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize(("msg", "passes"), [
    ({"type": "ViewerCameraMessage", **CAMERA}, True),
    ({"type": "ViewerCameraMessage", **{**CAMERA, "fov": 0.0}}, False),
    ({"type": "TransformControlsUpdateMessage", "name": "/x", "wxyz": (1, 0, 0, 0),
      "position": (0.5, 0.25, 0.0)}, True),
    ({"type": "TransformControlsUpdateMessage", "name": "/x", "wxyz": (0, 0, 0, 0),
      "position": (0.5, 0.25, 0.0)}, False),
    ({"type": "ScenePointerMessage", "event_type": "click", "ray_origin": (0, 0, 1),
      "ray_direction": (0, 0, -1), "screen_pos": ((0.5, 0.5),), "modifier": None}, True),
    ({"type": "ScenePointerMessage", "event_type": "click", "ray_origin": (NAN, 0, 1),
      "ray_direction": (0, 0, -1), "screen_pos": ((0.5, 0.5),), "modifier": None}, False),
    ({"type": "SomethingElse", "x": NAN}, True),
])
def test_gate_passes_what_a_page_sends_and_drops_the_rest(msg: dict[str, Any],
                                                          passes: bool) -> None:
    gate = InboundGate()
    raw = msgspec.msgpack.encode(msg)
    assert (gate(raw) == raw) is passes
    assert gate(b"\xc1 not msgpack") == b"\xc1 not msgpack"  # viser's own check refuses it


def test_an_upload_with_a_huge_name_or_number_gets_one_short_line(server: SandboxServer
                                                                   ) -> None:
    from tests.test_app_security import _upload

    c, sb = connect(server)
    try:
        before = sb.state.scene
        big = b'name = "x"\nbounds = [[0, 0], [1, 1]]\n[field]\nk_t = ' + b"9" * 5000 + b"\n"
        _upload(c, "n" * 5000 + ".toml", big, len(big))
        wait_for(lambda: "Upload rejected" in sb.state.message, what="the refusal")
        msg = sb.state.message
        assert "a number in it is too long" in msg and "\n" not in msg and len(msg) < 400
        assert sb.state.scene == before
        good = b'name = "fine"\nbounds = [[-1, -1], [1, 1]]\n'
        _upload(c, "<img src=x>" * 400 + ".toml", good, len(good))
        wait_for(lambda: sb.state.scene.name == "fine", what="the good upload")
        assert all(len(o) < 200 for o in sb.gui.scene_select.options)
    finally:
        c.close()


@pytest.mark.parametrize(("suffix", "deep"), [
    (".json", b'{"name": "x", "bounds": [[0, 0], [1, 1]], "description": '
     + b"[" * 5000 + b"]" * 5000 + b"}"),
    (".toml", b'name = "x"\nbounds = [[0, 0], [1, 1]]\ndescription = '
     + b"[" * 5000 + b"]" * 5000 + b"\n"),
])
def test_an_upload_nested_too_deep_gets_one_short_line(server: SandboxServer, suffix: str,
                                                       deep: bytes) -> None:
    """JSON and TOML nested 5000 deep raise RecursionError in their parsers; over the
    websocket it is one line in the panel like any other bad scene, and the scene stays."""
    from tests.test_app_security import _upload

    c, sb = connect(server)
    try:
        before = sb.state.scene
        _upload(c, "deep" + suffix, deep, len(deep))
        wait_for(lambda: "Upload rejected" in sb.state.message, what="the refusal")
        msg = sb.state.message
        assert "deep" + suffix in msg and "nested" in msg, msg
        assert "\n" not in msg and len(msg) < 400 and "Traceback" not in msg
        assert sb.state.scene == before
    finally:
        c.close()
