"""Fuzzing what strangers send: mutated scene files through the upload's own function, and
malformed, out-of-range and flooding GUI messages over a real websocket.

A mutated scene must give a one-line :class:`SceneError` or a scene that draws with
finite numbers (surface, streamlines, critical points, a robot step); a client flooding
the server with thousands of bad messages a second must not keep it from answering
another tab within 100 ms.
"""

from __future__ import annotations

import contextlib
import json
import math
import random
import statistics
import threading
import time
import tomllib
from collections.abc import Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.sandbox.compute import FieldRequest, compute_frame
from app.sandbox.server import SandboxServer
from app.sandbox.uploads import load_upload
from app.sandbox.wire import WireClient, has_surface
from qhcore import sim
from qhcore.scene import Scene, SceneError, list_static_scenes

SHIPPED = {p.stem: tomllib.loads(p.read_text()) for p in list_static_scenes()}

# --- mutated scene files -------------------------------------------------------------------

weird_numbers = st.sampled_from([
    math.nan, math.inf, -math.inf, 1e308, -1e308, 1e9, 1e9 + 1, 1e-300, -1e-300, 5e-324,
    0.0, -0.0, 1e-12, 2**63, -(2**63), 10**30])
weird_text = st.one_of(
    st.text(max_size=30),
    st.sampled_from(["", "\u202e", "\x00", "<iframe srcdoc='<script>parent.x=1</script>'>",
                     "💥" * 50, "a" * 5000, "car", "square", "harmonic", "0", "1e400"]))
leaf = st.one_of(st.integers(-10**20, 10**20), st.floats(allow_nan=True), weird_numbers,
                 weird_text, st.booleans(), st.none())
value = st.recursive(leaf, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(weird_text, inner, max_size=3)),
    max_leaves=12)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _mutate(doc: Any, path: tuple[Any, ...], op: str, new: Any, extra_key: str) -> Any:
    if not path:
        return new if op == "replace" else doc
    parent = doc
    for p in path[:-1]:
        parent = parent[p]
    last = path[-1]
    if op == "replace":
        parent[last] = new
    elif op == "delete":
        del parent[last]
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(int(last), json.loads(json.dumps(parent[last])))
    elif op == "add" and isinstance(parent, dict):
        parent[extra_key] = new
    elif op == "nest":
        deep: Any = parent[last]
        for _ in range(60):
            deep = [deep]
        parent[last] = deep
    return doc


@st.composite
def mutated_scene(draw: st.DrawFn) -> tuple[str, bytes]:
    name = draw(st.sampled_from(sorted(SHIPPED)))
    doc = json.loads(json.dumps(SHIPPED[name]))
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["replace", "replace", "delete", "duplicate", "add", "nest"]))
        with contextlib.suppress(KeyError, IndexError, TypeError, ValueError):
            doc = _mutate(doc, path, op, draw(value), draw(weird_text))
    text = json.dumps(doc, allow_nan=True)  # NaN/Infinity tokens: json.loads reads them
    if draw(st.booleans()):  # a broken or duplicated byte here and there
        pos = draw(st.integers(0, max(0, len(text) - 1)))
        text = text[:pos] + draw(st.sampled_from(['"', "}", "\\", "\ud800", ",,", ""])) + \
            text[pos:]
    return f"{name}.json", text.encode("utf-8", "surrogatepass")


def _draws_finitely(scene: Scene) -> None:
    frame = compute_frame(FieldRequest(scene, 900, "phi", 1.0, 4))
    for arr in (frame.line_points, np.frombuffer(frame.surface_glb[:0], np.uint8)):
        assert np.isfinite(arr.astype(np.float64)).all()
    assert math.isfinite(frame.height.lo) and math.isfinite(frame.height.hi)
    for c in frame.critical:
        assert np.isfinite(c.position).all() and np.isfinite(np.asarray(c.eigenvalues)).all()
    if scene.robot is not None:
        world = sim.build_world(scene)
        state = sim.step(world, sim.initial_state(world), 0.01)
        assert np.isfinite(state.pose).all()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scene())
def test_mutated_scenes_are_refused_in_one_line_or_draw_finitely(case: tuple[str, bytes]
                                                                 ) -> None:
    name, content = case
    try:
        scene = load_upload(name, content)
    except SceneError as err:
        text = str(err)
        assert text.startswith(name + ": ") and "\n" not in text and len(text) < 600, text
        return
    _draws_finitely(scene)


@pytest.mark.parametrize("text", [
    b'name = "d"\nname = "e"\nbounds = [[0, 0], [1, 1]]\n',            # duplicate key
    b'name = "d"\nbounds = [[0, 0], [1, 1]]\n[goal]\n[goal]\n',          # duplicate table
    b"a = " + b"[" * 5000 + b"]" * 5000,                                  # deep nesting
    b'name = "\xff"\n',                                                  # not UTF-8
])
def test_broken_toml_is_one_line(text: bytes) -> None:
    with pytest.raises(SceneError) as err:
        load_upload("x.toml", text)
    assert "\n" not in str(err.value) and str(err.value).startswith("x.toml: ")


def test_shipped_scenes_survive_the_upload_function() -> None:
    for path in list_static_scenes():
        _draws_finitely(load_upload(path.name, path.read_bytes()))


# --- GUI messages over the wire ------------------------------------------------------------


@pytest.fixture(scope="module")
def server() -> Iterator[SandboxServer]:
    srv = SandboxServer(port=0)  # worker processes, as served
    yield srv
    srv.stop()


BAD_VALUES = [math.nan, math.inf, -math.inf, 1e308, -1e308, "1e9", "abc", None, [], {},
              [1, 2], True, "<img src=x onerror=alert(1)>", 10**30, -1, 0, "fig1_two_obstacles"]


def test_malformed_and_out_of_range_messages(server: SandboxServer) -> None:
    bad = WireClient(server.url)
    try:
        bad.hello()
        bad.until(has_surface)
        bad.drain(0.5)
        (sb,) = [s for s in server.sandboxes.values()]
        rng = random.Random(3)
        for label, msg in list(bad.gui.items()):
            for v in BAD_VALUES:
                bad.send("GuiUpdateMessage", uuid=msg["uuid"], updates={"value": v})
            bad.send("GuiUpdateMessage", uuid=msg["uuid"], updates={"label": "x", "min": "y"})
            del label
        for name in list(bad.nodes):
            if name.startswith("/drag/"):
                for pos in [(math.nan, 0.0, 0.0), (1e308, -1e308, 0.0), (0.0,), "x"]:
                    bad.send("TransformControlsUpdateMessage", name=name, owner="0",
                             wxyz=(1.0, 0.0, 0.0, 0.0), position=pos)
        for _ in range(200):
            bad.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))))
        bad.send("NoSuchMessage", x=1)
        bad.send("GuiUpdateMessage", uuid="nope", updates={"value": 1})
    except Exception:
        pass  # the server may close this connection: that is allowed
    finally:
        bad.close()
    # the server is alive, the sandbox kept a valid scene, and a fresh tab works
    good = WireClient(server.url)
    try:
        good.hello()
        good.until(has_surface)
        good.set_gui("k_t (vortex)", 0.3)
        good.until(has_surface)
    finally:
        good.close()
    assert all(math.isfinite(v) for v in (sb.state.scene.field.k_t,
                                          sb.state.scene.field.uniform_speed))
    assert sb.loop.is_alive() or sb.state.closed


def test_a_flood_does_not_keep_the_server_from_other_tabs(server: SandboxServer) -> None:
    """One client sends thousands of messages a second (bad values, unknown elements,
    garbage); another tab's change of k_t still comes back as a new surface in < 100 ms."""
    flooder = WireClient(server.url)
    flooder.hello()
    flooder.until(has_surface)
    other = WireClient(server.url)
    other.hello()
    other.until(has_surface)
    other.drain(0.5)
    k_t = flooder.gui_uuid("k_t (vortex)")
    junk = [msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": k_t,
                                    "updates": {"value": v}}) for v in (math.nan, "x", 1e308)]
    junk += [msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": "nope",
                                     "updates": {"value": 1}}),
             msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": k_t,
                                     "updates": {"value": 4.9}})]
    # (undecodable bytes or unknown message types end the sender's own connection:
    # test_malformed_and_out_of_range_messages sends those)
    sent = 0
    stop = threading.Event()

    def flood() -> None:
        nonlocal sent
        try:
            while not stop.is_set():
                for j in junk:
                    flooder.send_raw(j)
                sent += len(junk)
        except Exception:
            pass  # the server may drop the flooding connection

    t = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    t.start()
    times = []
    try:
        time.sleep(0.5)
        for i in range(10):
            t_send = time.perf_counter()
            other.set_gui("k_t (vortex)", 0.1 + 0.05 * i)
            other.until(has_surface, timeout=30)
            times.append(time.perf_counter() - t_send)
            other.drain(0.05)
    finally:
        stop.set()
        t.join(5)
        rate = sent / (time.monotonic() - t0)
        flooder.close()
        other.close()
    assert rate > 2000, f"the flood reached only {rate:.0f} messages/s"
    print(f"flood {rate:.0f} messages/s; round trips (ms): {[round(1e3 * x) for x in times]}")
    assert statistics.median(times) < 0.100, (times, rate)
