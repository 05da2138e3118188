"""Start ``python -m sitl`` vehicles as real subprocesses on free TCP ports.

Used by the bridge, routing, survey and camera tests::

    with start_sitl("copter", speedup=10) as sim:
        url = sim.url          # "tcp:127.0.0.1:<5760 + 10*I>"
        url2 = sim.url_serial1 # the second port (5762 + 10*I), as ArduPilot's SERIAL1
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence

from sitl.ports import MAX_INSTANCE, free_instances

REPO = pathlib.Path(__file__).resolve().parents[2]


def free_instance(start: int = 20, stop: int = MAX_INSTANCE + 1) -> int:
    """Pick an instance (at most 255: ArduPilot keeps it in 8 bits) whose ports are all free:
    TCP 5760/5762/5763 + 10*I and the RC input's UDP 5501 + 10*I (:mod:`sitl.ports`)."""
    stop = min(stop, MAX_INSTANCE + 1)
    return free_instances(1, start=start, stop=stop, first=start + (os.getpid() * 7) % (stop - start))[0]


@dataclasses.dataclass
class SitlProcess:
    """A running ``python -m sitl`` process."""

    kind: str
    instance: int
    proc: subprocess.Popen[bytes]
    log_path: pathlib.Path

    @property
    def port(self) -> int:
        return 5760 + 10 * self.instance

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    @property
    def url_serial1(self) -> str:
        return f"tcp:127.0.0.1:{self.port + 2}"

    @property
    def url_serial2(self) -> str:
        return f"tcp:127.0.0.1:{self.port + 3}"

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


def _wait_port(port: int, proc: subprocess.Popen[bytes], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"sitl exited early with code {proc.returncode}")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            try:
                s.connect(("127.0.0.1", port))
                return
            except OSError:
                time.sleep(0.05)
    raise TimeoutError(f"sitl did not open port {port} in {timeout} s")


@contextlib.contextmanager
def start_sitl(
    kind: str,
    *,
    speedup: float = 1.0,
    extra: Sequence[str] = (),
    instance: int | None = None,
    log_dir: pathlib.Path | None = None,
    timeout: float = 20.0,
) -> Iterator[SitlProcess]:
    """Run ``python -m sitl KIND -I N --speedup X *extra`` until the block ends."""
    inst = free_instance() if instance is None else instance
    log_dir = log_dir or pathlib.Path(os.environ.get("TMPDIR", "/tmp"))
    log_path = log_dir / f"sitl-{kind}-{inst}-{os.getpid()}.log"
    cmd = [sys.executable, "-m", "sitl", kind, "-I", str(inst), "--speedup", str(speedup), *extra]
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    sim = SitlProcess(kind, inst, proc, log_path)
    try:
        _wait_port(sim.port, proc, timeout)
        yield sim
    except BaseException:
        sim.stop()
        raise
    else:
        sim.stop()
