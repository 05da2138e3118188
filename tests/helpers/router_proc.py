"""Run ``python -m sitl router`` as a real subprocess and learn the ports it listens on::

    with start_router("--listen", "tcp:127.0.0.1:0", "--to", sim.url) as router:
        url = router.listening[0]          # "tcp:127.0.0.1:<port it took>"
"""

from __future__ import annotations

import contextlib
import dataclasses
import selectors
import subprocess
import sys
import time
from collections.abc import Iterator

from tests.helpers.sitl_proc import REPO


@dataclasses.dataclass
class RouterProcess:
    """A running router: its process and the endpoints it printed (``tcp:HOST:PORT``)."""

    proc: subprocess.Popen[str]
    listening: list[str]
    output: list[str]


def _read_until_ready(proc: subprocess.Popen[str], timeout: float) -> list[str]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        assert proc.stdout is not None
        sel.register(proc.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not sel.select(timeout=0.1):
                if proc.poll() is not None:
                    break
                continue
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
            if lines[-1] == "router: ready":
                return lines
    raise RuntimeError(f"router not ready in {timeout} s (exit {proc.poll()}): {lines}")


@contextlib.contextmanager
def start_router(*args: str, timeout: float = 20.0) -> Iterator[RouterProcess]:
    """Run ``python -m sitl router *args`` until the block ends (SIGTERM, then kill)."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "router", *args, "--log-level", "INFO"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = _read_until_ready(proc, timeout)
        listening = [ln.split()[-1] for ln in lines if ln.startswith("router: listening ")]
        yield RouterProcess(proc, listening, lines)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
