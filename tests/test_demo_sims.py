"""``gcs demo`` starts its own simulators: a port another program holds is not taken for one of them."""

from __future__ import annotations

import asyncio
import socket
import sys

from gcs.commands.demo import _free_instances, _start_vehicle


def _listen_on_free_instance() -> tuple[socket.socket, int]:
    (inst,) = _free_instances(1)
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("0.0.0.0", 5760 + 10 * inst))
    s.listen(4)
    return s, inst


def test_a_port_held_by_another_program_is_reported_not_mistaken_for_the_simulator(tmp_path) -> None:
    """Two demos on one machine race for 5760 + 10*I: the port accepts connections (the other
    program's listener), but the simulator we started could not bind it and exited."""
    held, inst = _listen_on_free_instance()
    try:
        cmd = [sys.executable, "-m", "sitl", "rover", "-I", str(inst), "--speedup", "10"]
        got = asyncio.run(_start_vehicle(cmd, tmp_path / "rover.log", 5760 + 10 * inst))
        assert got is None
        assert b"address already in use" in (tmp_path / "rover.log").read_bytes()
    finally:
        held.close()


def test_the_simulator_is_started_when_its_port_is_free(tmp_path) -> None:
    (inst,) = _free_instances(1)

    async def start_and_stop() -> bytes:
        cmd = [sys.executable, "-m", "sitl", "rover", "-I", str(inst), "--speedup", "10"]
        proc = await _start_vehicle(cmd, tmp_path / "rover.log", 5760 + 10 * inst)
        assert proc is not None and proc.returncode is None
        proc.terminate()
        await proc.wait()
        return (tmp_path / "rover.log").read_bytes()

    assert f"Serial port 0 on TCP port {5760 + 10 * inst}".encode() in asyncio.run(start_and_stop())
