"""Helpers of the tests that drive a living session from outside, as a user's shell would."""
from __future__ import annotations

import json
import subprocess
import time

from launch.process import vantage_command


def vantage(*args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(vantage_command(*args), capture_output=True, text=True, timeout=timeout_s)


def wait_for(condition, what: str, timeout_s: float):
    """``condition()``'s first true value, polled; fails the test after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not (value := condition()):
        assert time.monotonic() < deadline, f"no {what} within {timeout_s:.0f} s"
        time.sleep(0.1)
    return value


def revisions(out) -> list:
    """result.json's ``revisions`` in ``out`` (none yet: it is replaced atomically, never half-written)."""
    try:
        return json.loads((out / "result.json").read_text()).get("revisions", [])
    except (OSError, ValueError):
        return []
