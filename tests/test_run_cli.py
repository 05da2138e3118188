"""``gcs run`` as an operator starts it: a subprocess against simulated vehicles over TCP.

It must announce its status API, fly the survey (images arrive and are placed), serve
``/status``, and stop cleanly on SIGINT with the survey exported.
"""

from __future__ import annotations

import json
import pathlib
import re
import signal
import subprocess
import sys
import threading
import time

import httpx
import pytest

from tests.helpers.sitl_proc import start_sitl

REPO = pathlib.Path(__file__).resolve().parents[1]

pytest.importorskip("sitl.world.world")


def _world(tmp: pathlib.Path) -> tuple[pathlib.Path, dict]:
    from sitl.world import generate_world

    w = tmp / "world"
    meta = generate_world(w, seed=3, size_m=(240.0, 180.0), gsd_m=0.2, blockages=1)
    return w, meta


def _read_lines(stream, lines: list[str]) -> None:
    for raw in iter(stream.readline, ""):
        lines.append(raw.rstrip())


@pytest.mark.slow
def test_gcs_run_flies_serves_status_and_stops_on_sigint(tmp_path) -> None:
    world, meta = _world(tmp_path)
    images = tmp_path / "images"
    images.mkdir()
    parm = REPO / "missions" / "copter_camera.parm"
    home, start = meta["home"], meta["rover_start"]
    copter_args = ["--home", f"{home['lat_deg']},{home['lon_deg']},{meta['ground_alt_m']},0", "--defaults", str(parm),
                   "--world", str(world), "--images", str(images)]
    rover_args = ["--sysid", "2", "--home", f"{start['lat_deg']},{start['lon_deg']},{meta['ground_alt_m']},0"]
    with start_sitl("copter", speedup=10, extra=copter_args) as copter, \
            start_sitl("rover", speedup=10, extra=rover_args) as rover:
        out = tmp_path / "out"
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs", "run", "--world", str(world), "--copter", copter.url,
             "--rover", rover.url, "--images", str(images), "--out", str(out), "--api-port", "0"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=_read_lines, args=(proc.stderr, lines), daemon=True)
        reader.start()
        try:
            url = None
            deadline = time.monotonic() + 30
            while url is None and time.monotonic() < deadline:
                for ln in lines:
                    m = re.search(r"status API: (http://\S+)/status", ln)
                    if m:
                        url = m.group(1)
                time.sleep(0.1)
            assert url, "\n".join(lines[-20:])
            status = {}
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline:
                status = httpx.get(f"{url}/status", timeout=5).json()
                if status["pipeline"]["images_ingested"] >= 3:
                    break
                time.sleep(0.5)
            assert status["pipeline"]["images_ingested"] >= 3, json.dumps(status["pipeline"])
            assert status["pipeline"]["survey_status"] in ("flying", "done")
            assert status["vehicles"]["copter"]["mode"] == "AUTO"
        finally:
            proc.send_signal(signal.SIGINT)
            rc = proc.wait(20)
        assert rc == 0, "\n".join(lines[-20:])
        assert (out / "survey.waypoints").is_file() and (out / "survey.plan").is_file()
        assert not any("Traceback" in ln for ln in lines), "\n".join(lines)
