"""Instances as ArduPilot SITL has them: 8 bits, ports 5760/5762/5763 + 10*I and UDP 5501 + 10*I.

``arducopter -I 263`` is instance 7 (``SITL_State::_instance`` is a ``uint8_t``) and listens on
5830; a helper that picked 263 waited for 8390 and failed before the test began.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from sitl.ports import MAX_INSTANCE, free_instances, instance_of, tcp_ports, udp_ports
from tests.helpers.sitl_proc import REPO, _wait_port, free_instance


def test_the_instance_is_kept_in_8_bits_as_arducopter_keeps_it():
    assert instance_of(263) == 7 and tcp_ports(263) == (5830, 5832, 5833)
    assert tcp_ports(MAX_INSTANCE) == (8310, 8312, 8313) and udp_ports(3) == (5531,)


def test_helpers_never_pick_an_instance_arducopter_cannot_hold():
    picks = [free_instance() for _ in range(3)] + free_instances(5, start=250)
    assert all(0 <= i <= MAX_INSTANCE for i in picks)
    with pytest.raises(RuntimeError):
        free_instances(7, start=250)            # 250..255 is all there is


def test_an_instance_whose_rc_input_port_is_taken_is_skipped():
    first = free_instances(1, start=20, stop=200)[0]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", udp_ports(first)[0]))    # what arducopter -I first would bind
        again = free_instances(1, start=first, stop=MAX_INSTANCE + 1)
    assert again != [first] and first < again[0] <= MAX_INSTANCE


def test_sitl_given_263_listens_where_arducopter_would(tmp_path):
    inst = free_instances(1, start=0, stop=200)[0]
    log = tmp_path / "sitl.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen([sys.executable, "-m", "sitl", "rover", "-I", str(inst + 256)],
                                cwd=REPO, stdout=fh, stderr=subprocess.STDOUT)
    try:
        _wait_port(tcp_ports(inst)[0], proc, 20.0)
    finally:
        proc.terminate()
        proc.wait(10)
    assert f"using instance {inst}" in log.read_text()
