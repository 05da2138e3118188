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

    proc: subprocess.Popen[bytes]
    listening: list[str]
    output: list[str]


def _read_until_ready(proc: subprocess.Popen[bytes], timeout: float) -> list[str]:
    """The router's lines up to ``router: ready`` (read from the raw pipe: select() on a buffered
    reader misses a line that arrived in the same chunk as the one before it)."""
    import os

    lines: list[str] = []
    buf = b""
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not sel.select(timeout=0.1):
                if proc.poll() is not None:
                    break
                continue
            chunk = os.read(fd, 65536)
            if not chunk:
                break
            buf += chunk
            *done, buf = buf.split(b"\n")
            for raw in done:
                lines.append(raw.decode(errors="replace").rstrip("\r"))
                if lines[-1] == "router: ready":
                    return lines
    raise RuntimeError(f"router not ready in {timeout} s (exit {proc.poll()}): {lines}")


@contextlib.contextmanager
def start_router(*args: str, timeout: float = 20.0) -> Iterator[RouterProcess]:
    """Run ``python -m sitl router *args`` until the block ends (SIGTERM, then kill)."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl", "router", *args, "--log-level", "INFO"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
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
