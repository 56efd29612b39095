"""Ctrl-C (SIGINT) and SIGTERM end a real ``qh-sandbox`` process within 2 s, with tabs
connected (and no longer reading: the server's sends to them are stuck), the simulation
playing and the compute workers running; after SIGKILL, SIGTERM or SIGINT no process of
the server is left and its port is free."""

from __future__ import annotations

import http.client
import multiprocessing
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.sandbox.server import STOP_TIMEOUT_S, SandboxServer
from app.sandbox.wire import WireClient, has_surface


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_a_busy_server(sig: signal.Signals) -> None:
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.main", "--port", str(port),
                             "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        out = ""
        for line in proc.stdout:
            out += line
            if "serving" in line:
                break
        assert f":{port}" in out, out
        tabs = []
        for _ in range(3):
            c = WireClient(f"http://127.0.0.1:{port}")
            c.hello()
            c.until(has_surface)
            c.click("Play")
            c.until(lambda msgs: any(m.get("name") == "/robot" and m.get("type") ==
                                     "SetPositionMessage" for m in msgs))  # the robot moves
            tabs.append(c)
        time.sleep(1.0)  # the tabs stop reading: the server's sends to them back up
        t_sig = time.monotonic()
        proc.send_signal(sig)
        out += proc.communicate(timeout=30)[0]
        elapsed = time.monotonic() - t_sig
        for c in tabs:
            c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    stopped = re.search(r"stopped \(([\d.]+) s\)", out)
    assert stopped is not None, out
    assert float(stopped.group(1)) <= STOP_TIMEOUT_S, out
    assert elapsed <= STOP_TIMEOUT_S + 1.0, (elapsed, out)  # + interpreter teardown
    assert "Traceback" not in out, out


# --- nothing outlives the server ----------------------------------------------------------

def _group(pgid: int) -> list[tuple[int, str]]:
    """Live processes of process group ``pgid``: (pid, command). Zombies are left out: they
    run nothing and hold no port (here no init reaps the orphans)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append((int(entry), cmd))
    return out


def _answers(port: int) -> bool:
    try:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
        conn.request("GET", "/", headers={"Host": f"127.0.0.1:{port}"})
        ok = conn.getresponse().status == 200
        conn.close()
        return ok
    except OSError:
        return False


def _serve(port: int) -> subprocess.Popen[str]:
    """``qh-sandbox serve --port P`` (the venv's own script), in a process group of its own,
    once it answers HTTP."""
    script = Path(sys.executable).parent / "qh-sandbox"
    if not script.exists():
        if os.environ.get("CI"):  # .ci/run installs it: its absence is a failure there
            pytest.fail(f"{script} is missing: .ci/run should have installed it")
        pytest.skip("no qh-sandbox script beside this interpreter (pip install -e .)")
    proc = subprocess.Popen([str(script), "serve", "--port", str(port), "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while not _answers(port):
        assert proc.poll() is None and time.monotonic() < deadline, "the server did not start"
        time.sleep(0.1)
    return proc


def _gone(pgid: int, within_s: float = 5.0) -> list[tuple[int, str]]:
    deadline = time.monotonic() + within_s
    while (left := _group(pgid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT],
                         ids=["SIGKILL", "SIGTERM", "SIGINT"])
def test_nothing_outlives_the_server_and_its_port_is_free(sig: signal.Signals) -> None:
    """The server, its compute workers and multiprocessing's resource tracker are one
    process group; after the server ends, however, none of them is left and a new server
    starts on the same port (a child that kept the port once made the restart fail)."""
    port = _free_port()
    proc = _serve(port)
    restarted = c = None
    try:
        c = WireClient(f"http://127.0.0.1:{port}")
        c.hello()
        c.until(has_surface)  # the workers have computed
        members = _group(proc.pid)
        assert len(members) >= 3, members  # the server, two workers (and the tracker)
        proc.send_signal(sig)
        proc.wait(30)
        assert _gone(proc.pid) == []
        restarted = _serve(port)
        assert _answers(port)
    finally:
        if c is not None:
            c.close()
        for p in (proc, restarted):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    restarted.send_signal(signal.SIGTERM)  # (already killed if an assert failed above)
    restarted.wait(30)
    assert _gone(restarted.pid) == []


def test_a_forked_child_does_not_keep_the_port() -> None:
    """A child forked from the server without exec, as viser's share code started its
    tunnel process, closes its copy of the listening socket: the port is free once the
    server stops, while the child lives on."""
    port = _free_port()
    srv = SandboxServer(port=port, workers=0)
    child = multiprocessing.get_context("fork").Process(target=time.sleep, args=(60,),
                                                        daemon=True)
    try:
        child.start()
        srv.stop()
        assert child.is_alive()
        again = SandboxServer(port=port, workers=0)  # ServeError if the port is held
        again.stop()
    finally:
        child.kill()
        child.join()
