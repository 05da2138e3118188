"""``python -m gcs mission ...`` / ``gcs vehicle`` as subprocesses against ``sitl/``."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from autopilot_bridge.missionfile import load_mission, save_mission
from autopilot_bridge.types import MissionItem, items_equal
from tests.bridge.conftest import make_items
from tests.conftest import REPO, shared_path
from tests.helpers.sitl_proc import start_sitl


def gcs(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcs", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def copter():
    with start_sitl("copter", speedup=10, extra=["--loss", "0.1", "--seed", "9"]) as sim:
        yield sim


@pytest.mark.slow
def test_cli_upload_download_vehicle_clear(copter, tmp_path):
    items = make_items(80)
    src = tmp_path / "m.waypoints"
    save_mission(src, items)
    r = gcs("mission", "upload", copter.url, str(src), "--json", "--timeout", "30")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["mission"]["count"] == 80 and summary["mission"]["verified"]
    assert "uploaded and verified" in r.stderr

    out = tmp_path / "back.plan"
    r = gcs("mission", "download", copter.url, str(out), "--timeout", "30")
    assert r.returncode == 0, r.stderr
    back = load_mission(out).items
    assert len(back) == 80 and all(items_equal(a, b) for a, b in zip(items, back))

    r = gcs("vehicle", copter.url, "--json", "--wait", "2")
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    assert st["kind"] == "copter" and st["sysid"] == 1 and st["armed"] is False
    assert st["mode"] == "STABILIZE" and st["mission_total"] == 79

    r = gcs("mission", "clear", copter.url)
    assert r.returncode == 0, r.stderr
    r = gcs("mission", "download", copter.url, str(tmp_path / "empty.waypoints"))
    assert r.returncode == 0, r.stderr
    assert len(load_mission(tmp_path / "empty.waypoints").items) <= 1


def test_cli_rejected_upload_is_one_line(copter, tmp_path):
    items = make_items(8)
    items[3] = MissionItem(seq=3, command=9999, frame=3, x=-35.36, y=149.16, z=10)
    bad = tmp_path / "bad.waypoints"
    save_mission(bad, items)
    r = gcs("mission", "upload", copter.url, str(bad), "--timeout", "30")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == "upload rejected: MAV_MISSION_UNSUPPORTED at item 3"


@pytest.mark.slow
def test_cli_no_space_and_unknown_sysid(copter, tmp_path):
    big = tmp_path / "big.waypoints"
    save_mission(big, make_items(701))                  # ArduPilot SITL copter holds 700
    r = gcs("mission", "upload", copter.url, str(big), "--timeout", "30")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines()[-1] == "upload rejected: MAV_MISSION_NO_SPACE"
    r = gcs("vehicle", copter.url, "--sysid", "9", "--timeout", "1.5")
    assert r.returncode == 1 and "sysid 9" in r.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_cli_errors_without_vehicle(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    f = tmp_path / "m.waypoints"
    save_mission(f, make_items(3))
    r = gcs("mission", "upload", f"tcp:127.0.0.1:{port}", str(f), "--timeout", "2")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1
    assert "cannot connect" in r.stderr
    r = gcs("mission", "clear", "tcpx:1.2.3.4:5")
    assert r.returncode == 2 and "unknown scheme 'tcpx'" in r.stderr
    r = gcs("mission", "upload", f"tcp:127.0.0.1:{port}", str(tmp_path / "missing.plan"))
    assert r.returncode == 1 and "missing.plan" in r.stderr


def test_cli_convert_roundtrip(tmp_path):
    src = shared_path("missions_qgc_wpl", "ardupilot__ArduRover_Tests__DriveMission__rover1.txt")
    plan = tmp_path / "rover1.plan"
    back = tmp_path / "rover1.waypoints"
    assert gcs("mission", "convert", str(src), str(plan)).returncode == 0
    r = gcs("mission", "convert", str(plan), str(back))
    assert r.returncode == 0, r.stderr
    a, b = load_mission(src).items, load_mission(back).items
    assert len(a) == len(b) and all(items_equal(x, y, compare_home=True) for x, y in zip(a, b))
