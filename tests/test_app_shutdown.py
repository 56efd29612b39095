"""Ctrl-C (SIGINT) and SIGTERM end a real ``qh-sandbox`` process within 2 s, with tabs
connected (and no longer reading: the server's sends to them are stuck), the simulation
playing and the compute workers running."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time

import pytest

from app.sandbox.server import STOP_TIMEOUT_S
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
