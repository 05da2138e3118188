"""Start a vehicle for a conformance test: ``python -m sitl`` or real ArduPilot SITL.

A conformance test runs the same check on both; the real one runs when the environment
variable ``ARDUPILOT_DIR`` names an ArduPilot checkout with built SITL binaries
(``./waf configure --board sitl && ./waf copter rover``), and is skipped otherwise with
the reason::

    @pytest.mark.parametrize("backend", BACKENDS)
    def test_x(backend, tmp_path):
        with start_vehicle(backend, "copter", tmp_path, speedup=10) as v:
            conn = connect(v.url)
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import signal
import subprocess
from collections.abc import Iterator, Sequence

import pytest

from sitl.ports import tcp_ports
from tests.helpers.sitl_proc import _wait_port, free_instance, start_sitl

CMAC_HOME = "-35.363261,149.165230,584,353"

#: The two implementations a conformance test runs on.
BACKENDS = ("sitl", "ardupilot")

_BINARY = {"copter": "arducopter", "rover": "ardurover"}
_MODEL = {"copter": "+", "rover": "rover"}


def ardupilot_dir() -> pathlib.Path | None:
    """``$ARDUPILOT_DIR`` when set."""
    d = os.environ.get("ARDUPILOT_DIR")
    return pathlib.Path(d) if d else None


def real_binary(kind: str) -> pathlib.Path:
    """Path of the real SITL binary, or skip the test saying why there is none."""
    d = ardupilot_dir()
    if d is None:
        pytest.skip("ARDUPILOT_DIR is not set: the real-ArduPilot half of this conformance "
                    "test needs an ArduPilot checkout with built SITL (./waf copter rover)")
    exe = d / "build" / "sitl" / "bin" / _BINARY[kind]
    if not exe.is_file():
        pytest.skip(f"ARDUPILOT_DIR={d} has no {exe} (build it: ./waf configure --board sitl "
                    f"&& ./waf {'copter' if kind == 'copter' else 'rover'})")
    return exe


@dataclasses.dataclass
class Vehicle:
    """A running vehicle process (either backend)."""

    backend: str
    kind: str
    instance: int
    proc: subprocess.Popen[bytes] | None

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{tcp_ports(self.instance)[0]}"


def _parm_file(tmp: pathlib.Path, kind: str, lines: Sequence[str]) -> pathlib.Path | None:
    if not lines:
        return None
    p = tmp / f"{kind}-extra.parm"
    p.write_text("".join(f"{ln}\n" for ln in lines))
    return p


@contextlib.contextmanager
def _real(kind: str, tmp: pathlib.Path, *, speedup: float, params: Sequence[str],
          home: str) -> Iterator[Vehicle]:
    exe = real_binary(kind)
    d = ardupilot_dir()
    assert d is not None
    inst = free_instance()
    defaults = [str(d / "Tools" / "autotest" / "default_params" / f"{kind}.parm")]
    extra = _parm_file(tmp, kind, params)
    if extra is not None:
        defaults.append(str(extra))
    cmd = [str(exe), "-S", "-w", "--model", _MODEL[kind], "--speedup", str(speedup),
           "-I", str(inst), "--home", home, "--defaults", ",".join(defaults)]
    with open(tmp / f"{kind}-{inst}.log", "wb") as log:
        proc = subprocess.Popen(cmd, cwd=tmp, stdout=log, stderr=subprocess.STDOUT)
    try:
        _wait_port(tcp_ports(inst)[0], proc, 30.0)
        yield Vehicle("ardupilot", kind, inst, proc)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


@contextlib.contextmanager
def start_vehicle(backend: str, kind: str, tmp: pathlib.Path, *, speedup: float = 10.0,
                  params: Sequence[str] = (), home: str = CMAC_HOME,
                  sitl_args: Sequence[str] = ()) -> Iterator[Vehicle]:
    """Run ``kind`` on ``backend`` ("sitl" or "ardupilot") with extra parameter lines.

    ``sitl_args`` are extra ``python -m sitl`` options (ignored for real ArduPilot).
    """
    if backend == "ardupilot":
        with _real(kind, tmp, speedup=speedup, params=params, home=home) as v:
            yield v
        return
    extra = ["--home", home, *sitl_args]
    parm = _parm_file(tmp, kind, params)
    if parm is not None:
        extra += ["--defaults", str(parm)]
    with start_sitl(kind, speedup=speedup, extra=extra, log_dir=tmp) as sim:
        yield Vehicle("sitl", kind, sim.instance, None)
