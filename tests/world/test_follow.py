"""Triggered pictures: one image per CAMERA_FEEDBACK, over real TCP.

1. Against a tiny ArduPilot-like peer written here with pymavlink's codec (a TCP server that
   sends HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE and CAMERA_FEEDBACK, one of them twice).
2. Against ``python -m sitl copter`` flying an AUTO survey with distance triggering, with the
   ``python -m sitl camera`` CLI following its second port (as with ArduPilot's SERIAL1).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import exifread
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.camera.follow import follow
from tests.helpers.sitl_proc import REPO, start_sitl
from tests.sitl.mavclient import booting

LAT0, LON0 = -35.363261, 149.165230


def _deg(tag, ref):
    d, m, s = (float(v.num) / float(v.den) for v in tag.values)
    v = d + m / 60 + s / 3600
    return -v if str(ref) in ("S", "W") else v


class _Peer(threading.Thread):
    """An autopilot stand-in: accepts one TCP client and plays a short camera log to it."""

    def __init__(self, shots: list[tuple[int, float, float]]) -> None:
        super().__init__(daemon=True)
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.shots = shots
        self.got_from_client: list[str] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:  # reported by the test
            self.error = exc

    def _run(self) -> None:
        self.srv.settimeout(10)
        conn, _ = self.srv.accept()
        conn.settimeout(0.05)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        parser = mavlink2.MAVLink(None)
        send = lambda m: conn.sendall(m.pack(mav))
        hb = mavlink2.MAVLink_heartbeat_message(2, 3, 217, 3, 4, 3)  # quadrotor, ArduPilot, AUTO, armed
        deadline = time.monotonic() + 10
        while not self.got_from_client and time.monotonic() < deadline:  # wait for the follower to talk
            send(hb)
            self._drain(conn, parser)
        for k, (idx, lat, lon) in enumerate(self.shots):
            send(mavlink2.MAVLink_global_position_int_message(1000 * k, int(lat * 1e7), int(lon * 1e7),
                                                              634000, 50000, 0, 0, 0, 9000))
            send(mavlink2.MAVLink_attitude_message(1000 * k, 0.02, -0.01, 1.57, 0, 0, 0))
            send(mavlink2.MAVLink_camera_feedback_message(
                1_767_225_600_000_000 + k * 2_000_000, 255, 0, idx, int(lat * 1e7), int(lon * 1e7),
                634.0, 50.0, 1.0, -0.5, 90.0, 4.5, 0, idx))
            try:
                send(hb)
                self._drain(conn, parser)
            except OSError:
                if k < len(self.shots) - 1:
                    raise  # the follower left before the last picture
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # keep the link alive until the follower leaves
            try:
                send(hb)
                if self._drain(conn, parser) is False:
                    break
            except OSError:
                break
            time.sleep(0.1)
        conn.close()
        self.srv.close()

    def _drain(self, conn, parser) -> bool:
        try:
            data = conn.recv(4096)
        except TimeoutError:
            return True
        except ConnectionResetError:
            return False
        if not data:
            return False
        for m in parser.parse_buffer(data) or []:
            self.got_from_client.append(m.get_type())
        return True


def test_follower_writes_one_image_per_camera_feedback(small_world_dir, tmp_path):
    shots = [(1, LAT0, LON0), (2, LAT0, LON0 + 0.0002), (2, LAT0, LON0 + 0.0002), (3, LAT0 + 0.0002, LON0 + 0.0002)]
    peer = _Peer(shots)
    peer.start()
    n = follow(small_world_dir, f"tcp:127.0.0.1:{peer.port}", tmp_path / "images", count=3,
               connect_timeout_s=10, idle_timeout_s=10)
    peer.join(15)
    assert peer.error is None, peer.error
    assert n == 3
    names = sorted(p.name for p in (tmp_path / "images").glob("*.jpg"))
    assert names == ["IMG_00001.jpg", "IMG_00002.jpg", "IMG_00003.jpg"]  # the duplicate is ignored
    for idx, lat, lon in (shots[0], shots[1], shots[3]):
        with (tmp_path / "images" / f"IMG_{idx:05d}.jpg").open("rb") as f:
            t = exifread.process_file(f, details=False)
        assert _deg(t["GPS GPSLatitude"], t["GPS GPSLatitudeRef"]) == pytest.approx(lat, abs=2e-7)
        assert _deg(t["GPS GPSLongitude"], t["GPS GPSLongitudeRef"]) == pytest.approx(lon, abs=2e-7)
        truth = json.loads((tmp_path / "truth" / f"IMG_{idx:05d}.json").read_text())
        assert truth["yaw_deg"] == 90.0 and truth["alt_agl_m"] == 50.0
    assert "HEARTBEAT" in peer.got_from_client and "COMMAND_LONG" in peer.got_from_client  # interval request


def _recv(mav, types, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = mav.recv_match(type=types, blocking=True, timeout=0.5)
        if msg is not None:
            return msg
    raise TimeoutError(f"no {types} in {timeout_s} s")


def _item(seq, frame, cmd, p1=0.0, p2=0.0, p3=0.0, lat=0.0, lon=0.0, alt=0.0):
    return (seq, frame, cmd, p1, p2, p3, lat, lon, alt)


def _recv_until(mav, pred, timeout_s):
    """The first HEARTBEAT of the autopilot matching ``pred``."""
    deadline = time.monotonic() + timeout_s
    while True:
        hb = _recv(mav, ["HEARTBEAT"], max(0.5, deadline - time.monotonic()))
        if hb.get_srcComponent() == 1 and pred(hb):
            return hb


def _upload(mav, items):
    mav.mav.mission_count_send(mav.target_system, mav.target_component, len(items), 0)
    while True:
        msg = _recv(mav, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 10)
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == 0, f"mission upload refused: {msg}"
            return
        seq, frame, cmd, p1, p2, p3, lat, lon, alt = items[msg.seq]
        mav.mav.mission_item_int_send(mav.target_system, mav.target_component, seq, frame, cmd, 0, 1,
                                      p1, p2, p3, 0, round(lat * 1e7), round(lon * 1e7), alt, 0)


def _command(mav, cmd, *params):
    mav.mav.command_long_send(mav.target_system, mav.target_component, cmd, 0, *params, *[0] * (7 - len(params)))
    while True:
        ack = _recv(mav, ["COMMAND_ACK"], 5)
        if ack.command == cmd:
            return ack.result


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_triggered_survey_on_sitl_copter_gives_an_image_per_feedback(small_world_dir, tmp_path):
    defaults = tmp_path / "camera.parm"
    defaults.write_text("CAM1_TYPE 1\nCAM_AUTO_ONLY 1\n")
    g, w = 3, 0  # MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL
    items = [
        _item(0, w, 16, lat=LAT0, lon=LON0, alt=584.0),
        _item(1, g, 22, alt=40.0),
        _item(2, g, 206, p1=25.0, p3=1.0),  # DO_SET_CAM_TRIGG_DIST 25 m, trigger now
        _item(3, g, 16, lat=LAT0, lon=LON0 + 0.0012, alt=40.0),
        _item(4, g, 16, lat=LAT0 - 0.0006, lon=LON0 + 0.0012, alt=40.0),
        _item(5, g, 206, p1=0.0, p3=1.0),
        _item(6, g, 20),  # RTL
    ]
    with start_sitl("copter", speedup=10, extra=["--defaults", str(defaults)], log_dir=tmp_path) as sim:
        cam = subprocess.Popen(
            [sys.executable, "-m", "sitl", "camera", "--world", str(small_world_dir), "--link", sim.url_serial1,
             "--images", str(tmp_path / "images"), "--timeout", "20"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(iter(cam.stderr.readline, "")), daemon=True)
        reader.start()
        mav = mavutil.mavlink_connection(sim.url, source_system=255, source_component=190, autoreconnect=False)
        try:
            mav.wait_heartbeat(timeout=15)
            mav.mav.request_data_stream_send(mav.target_system, mav.target_component, 0, 4, 1)
            _recv_until(mav, lambda m: not booting(m), 15)  # NO_SPACE during the start-up
            _upload(mav, items)
            deadline = time.monotonic() + 30
            while not any("following system" in ln for ln in lines):  # the camera is listening
                assert cam.poll() is None and time.monotonic() < deadline, "".join(lines)[-2000:]
                time.sleep(0.1)
            while _recv(mav, ["GPS_RAW_INT"], 30).fix_type < 3:
                pass
            assert _command(mav, 176, 1, 5) == 0  # LOITER
            deadline = time.monotonic() + 30
            while _command(mav, 400, 1) != 0:  # arm once the pre-arm checks pass
                assert time.monotonic() < deadline, "copter did not arm"
                time.sleep(0.5)
            assert _command(mav, 176, 1, 3) == 0  # AUTO
            feedback = []
            deadline = time.monotonic() + 80
            while time.monotonic() < deadline:
                mav.mav.rc_channels_override_send(mav.target_system, mav.target_component, 0, 0, 1500, 0, 0, 0, 0, 0)
                msg = mav.recv_match(type=["CAMERA_FEEDBACK", "MISSION_CURRENT"], blocking=True, timeout=0.5)
                if msg is None:
                    continue
                if msg.get_type() == "CAMERA_FEEDBACK":
                    feedback.append((msg.img_idx, msg.lat / 1e7, msg.lng / 1e7))
                elif msg.seq >= 6:
                    break
            else:
                pytest.fail(f"mission did not reach RTL; {len(feedback)} shots\n{sim.log()[-2000:]}")
            quiet_until = time.monotonic() + 2.0  # the last shot (seq 5) may come after MISSION_CURRENT 6
            while time.monotonic() < quiet_until:
                msg = mav.recv_match(type="CAMERA_FEEDBACK", blocking=True, timeout=0.2)
                if msg is not None:
                    feedback.append((msg.img_idx, msg.lat / 1e7, msg.lng / 1e7))
                    quiet_until = time.monotonic() + 2.0
            want = {f"IMG_{i:05d}.jpg" for i, _, _ in feedback}
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and {p.name for p in (tmp_path / "images").glob("*.jpg")} < want:
                time.sleep(0.2)
        finally:
            mav.close()
            cam.terminate()
            out = cam.communicate(timeout=20)[0]
            reader.join(5)
            err = "".join(lines)
    assert len(feedback) >= 5, feedback
    assert cam.returncode == 0, err[-2000:]
    assert json.loads(out.strip().splitlines()[-1])["images"] == len(feedback)
    assert {p.name for p in (tmp_path / "images").glob("*.jpg")} == want
    for idx, lat, lon in feedback:
        truth = json.loads((tmp_path / "truth" / f"IMG_{idx:05d}.json").read_text())
        assert (truth["lat_deg"], truth["lon_deg"]) == pytest.approx((lat, lon), abs=2e-7)


def test_feedback_without_position_or_attitude_uses_the_latest_telemetry():
    from types import SimpleNamespace as NS

    from sitl.camera.follow import event_from_feedback

    fb = NS(img_idx=4, time_usec=5, lat=0, lng=0, alt_msl=0.0, alt_rel=0.0, roll=0.0, pitch=0.0, yaw=0.0)
    pos = NS(lat=-353632610, lon=1491652300, alt=634_000, relative_alt=50_000)
    att = NS(roll=0.1, pitch=-0.05, yaw=-1.5707963)
    ev = event_from_feedback(fb, pos, att)
    assert (ev.lat_deg, ev.lon_deg, ev.alt_msl_m, ev.alt_rel_m) == pytest.approx((LAT0, LON0, 634.0, 50.0))
    assert (ev.roll_deg, ev.pitch_deg, ev.yaw_deg) == pytest.approx((5.7296, -2.8648, 270.0), abs=1e-3)
    full = NS(img_idx=5, time_usec=5, lat=-353632000, lng=1491652000, alt_msl=600.0, alt_rel=16.0,
              roll=1.0, pitch=2.0, yaw=359.5)
    ev = event_from_feedback(full, pos, att)
    assert (ev.lat_deg, ev.alt_rel_m, ev.roll_deg, ev.yaw_deg) == pytest.approx((-35.3632, 16.0, 1.0, 359.5))


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_camera_cli_flies_a_mission_file_and_stops_when_the_copter_lands(small_world_dir, tmp_path):
    defaults = tmp_path / "camera.parm"
    defaults.write_text("CAM1_TYPE 1\n")
    mission = tmp_path / "m.waypoints"
    rows = [(0, 0, 16, 0, 0, LAT0, LON0, 584.0), (1, 3, 22, 0, 0, 0, 0, 30.0), (2, 3, 206, 20, 1, 0, 0, 0),
            (3, 3, 16, 0, 0, LAT0, LON0 + 0.0008, 30.0), (4, 3, 206, 0, 1, 0, 0, 0), (5, 3, 20, 0, 0, 0, 0, 0)]
    mission.write_text("QGC WPL 110\n" + "".join(
        f"{s}\t{int(s == 0)}\t{fr}\t{c}\t{p1}\t0\t{p3}\t0\t{la}\t{lo}\t{alt}\t1\n" for s, fr, c, p1, p3, la, lo, alt in rows))
    with start_sitl("copter", speedup=10, extra=["--defaults", str(defaults)], log_dir=tmp_path) as sim:
        run = subprocess.run(
            [sys.executable, "-m", "sitl", "camera", "--world", str(small_world_dir), "--link", sim.url_serial1,
             "--images", str(tmp_path / "images"), "--mission", str(mission), "--timeout", "30"],
            cwd=REPO, capture_output=True, text=True, timeout=100, check=False)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "disarmed after the mission" in run.stderr
    n = json.loads(run.stdout.strip().splitlines()[-1])["images"]
    names = sorted(p.name for p in (tmp_path / "images").glob("*.jpg"))
    assert n >= 4 and names == [f"IMG_{i:05d}.jpg" for i in range(1, n + 1)]
