"""The sandbox's allocator setting: freed update memory is reused, not faulted back in."""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import pytest

# Ten 1 MB arrays made, written and freed, like one update's temporaries; page faults are
# counted over the last 20 of 30 cycles. Run in a fresh interpreter: the setting is global.
_CYCLES = """
import json, resource, sys
import numpy as np
from app.sandbox.allocator import keep_freed_memory
took = keep_freed_memory() if sys.argv[1] == "tuned" else None
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for cycle in range(30):
    if cycle == 10:
        start = faults()
    arrays = [np.ones(131072) for _ in range(10)]
    del arrays
print(json.dumps({"took": took, "faults_per_cycle": (faults() - start) / 20}))
"""


def cycle_faults(mode: str) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", _CYCLES, mode], capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(out.stdout)


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc",
                    reason="mallopt thresholds are glibc's")
def test_freed_update_memory_is_reused() -> None:
    tuned = cycle_faults("tuned")
    assert tuned["took"] is True
    pages_per_cycle = 10 * 131072 * 8 / 4096  # 2560
    assert tuned["faults_per_cycle"] < 0.05 * pages_per_cycle
    # glibc's defaults hand the memory back and fault it in again (what the setting fixes);
    # reported, not asserted: that is glibc's business.
    print("faults per cycle, default:", cycle_faults("default")["faults_per_cycle"],
          "tuned:", tuned["faults_per_cycle"])


def test_other_platforms_are_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    from app.sandbox import allocator

    monkeypatch.setattr(allocator.sys, "platform", "darwin")
    assert allocator.keep_freed_memory() is False
