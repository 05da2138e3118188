"""Bad input, end to end: the real daemon meets bad files and bad MAVLink bytes and keeps serving.

One :class:`gcs.daemon.Daemon` (with its status API on a free port) runs for the module with

* an images folder holding truncated / corrupt JPEGs, JPEGs without EXIF or with absurd GPS
  and altitude, an empty file and a PNG named ``.jpg``, next to good geotagged frames;
* a malformed prior road network (the survey is planned over it once the copter is there);
* a ``python -m sitl`` copter, and as "rover" a TCP peer that mixes frames with a bad CRC,
  frames of unknown message ids and garbage into its HEARTBEATs.

Each bad file must show up in ``/status`` (count by reason, a note naming the file and the
field), the good frames must still be placed, the rover link must stay up with the dropped
frames counted, and the API must answer throughout. Malformed settings, mission and road
files are fed to the CLI, which must exit with a message naming the file and the field.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import os
import pathlib
import socket
import struct
import threading
import time

import cv2
import httpx
import numpy as np
import piexif
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.cli import main as gcs_main
from gcs.daemon import Daemon
from gcs.geo.crs import LocalFrame
from gcs.settings import Settings
from tests.helpers.sitl_proc import start_sitl
from tests.imagery import synth

START_LONLAT = (-91.994, 46.8426)
GOAL_LONLAT = (-91.990, 46.8440)


# ----------------------------------------------------------------------------- the bad files
def _ortho() -> synth.Ortho:
    """A textured north-up ortho (blurred noise + lines): enough ORB features to place frames."""
    rng = np.random.default_rng(5)
    img = cv2.GaussianBlur(rng.integers(0, 255, (1200, 1600, 3), dtype=np.uint8), (0, 0), 2.0)
    for _ in range(120):
        p0, p1 = rng.integers(0, 1600, 2), rng.integers(0, 1200, 2)
        cv2.line(img, (int(p0[0]), int(p1[0])), (int(p0[1]), int(p1[1])), tuple(int(c) for c in rng.integers(0, 255, 3)), 3)
    fr = LocalFrame.around(*START_LONLAT)
    e0, n0 = fr.to_xy(*START_LONLAT)
    return synth.Ortho(img, 0.1, float(e0), float(n0), fr)


def _plain_jpeg() -> bytes:
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def _with_gps(lat: float, lon: float, alt: float) -> bytes:
    out = io.BytesIO()
    piexif.insert(synth.exif_bytes(lat, lon, alt, img_idx=90), _plain_jpeg(), out)
    return out.getvalue()


#: file name -> (content maker, field named in the rejection, words of the reason)
BAD_FILES = {
    "truncated.jpg": (lambda good: good[: len(good) // 2], "jpeg", "truncated"),
    "garbage.jpg": (lambda good: os.urandom(5000), "jpeg", "not a JPEG"),
    "no_exif.jpg": (lambda good: _plain_jpeg(), "GPSLatitude/GPSLongitude", "no GPS position"),
    "lat_95.jpg": (lambda good: _with_gps(95.0, -91.99, 260.0), "GPSLatitude", "out of range"),
    "alt_25km.jpg": (lambda good: _with_gps(46.84, -91.99, 25000.0), "GPSAltitude", ""),
    "empty.jpg": (lambda good: b"", "jpeg", ""),
    "png_inside.jpg": (lambda good: cv2.imencode(".png", np.zeros((32, 32, 3), np.uint8))[1].tobytes(),
                       "jpeg", "not a JPEG"),
}


def _write_inputs(tmp: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, list[str]]:
    images = tmp / "images"
    frames = tmp / "frames"
    shots = synth.render_sequence(_ortho(), frames, synth.lawnmower(_ortho(), n_lines=1, per_line=4, step_m=8.0,
                                                                   start_m=(40.0, 40.0)),
                                  rng=np.random.default_rng(3), gps_noise_m=1.0)
    images.mkdir()
    good = shots[0].path.read_bytes()
    for name, (make, _, _) in BAD_FILES.items():
        (images / name).write_bytes(make(good))
    for s in shots:
        (images / s.path.name).write_bytes(s.path.read_bytes())
    (images / "notes.png").write_bytes(cv2.imencode(".png", np.zeros((32, 32, 3), np.uint8))[1].tobytes())
    prior = tmp / "prior_roads.geojson"
    prior.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", '
                     '"geometry": {"type": "LineString", "coordinates": [[-91.99, "north"]]}}]}')
    return images, prior, [s.path.name for s in shots]


# ----------------------------------------------------------------------------- a noisy rover peer
class NoisyRover:
    """A TCP "rover" sending HEARTBEATs with bad-CRC frames, unknown-id frames and garbage between them."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.sent = {"heartbeat": 0, "bad_crc": 0, "unknown_id": 0}
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _frames(self, mav) -> list[tuple[str, bytes]]:
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                               mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, 3, 3)
        good = bytes(hb.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        bad_crc = bytearray(hb.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        bad_crc[-1] ^= 0xA5
        unknown = bytearray(hb.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        unknown[7:10] = struct.pack("<I", 0x0ABCDE)[:3]  # a message id no dialect has
        return [("heartbeat", good), ("bad_crc", bytes(bad_crc)), ("unknown_id", bytes(unknown)),
                ("garbage", b"\x00\x13\x37garbage between frames\x55")]

    def _serve(self) -> None:
        self.sock.settimeout(0.2)
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
            conn.setblocking(False)
            with conn:
                while not self.stop.is_set():
                    try:
                        for kind, frame in self._frames(mav):
                            conn.sendall(frame)
                            if kind in self.sent:
                                self.sent[kind] += 1
                        with contextlib.suppress(BlockingIOError):
                            if conn.recv(65536) == b"":
                                break
                    except OSError:
                        break
                    time.sleep(0.2)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.sock.close()


# ----------------------------------------------------------------------------- the daemon run
class Run:
    def __init__(self, url: str, images: list[str], prior: pathlib.Path, rover: NoisyRover, out: pathlib.Path):
        self.url, self.good, self.prior, self.rover, self.out = url, images, prior, rover, out

    def status(self) -> dict:
        r = httpx.get(f"{self.url}/status", timeout=5)
        assert r.status_code == 200
        return r.json()

    def wait(self, pred, what: str, timeout: float = 30.0) -> dict:
        deadline = time.monotonic() + timeout
        st: dict = {}
        while time.monotonic() < deadline:
            st = self.status()
            if pred(st):
                return st
            time.sleep(0.2)
        raise AssertionError(f"timed out waiting for {what}: pipeline={st.get('pipeline')} notes={st.get('notes')}")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad_input")
    images, prior, good = _write_inputs(tmp)
    rover = NoisyRover()
    home = f"{START_LONLAT[1]},{START_LONLAT[0]},200,0"
    with start_sitl("copter", speedup=10, extra=["--gps-warmup", "0", "--home", home]) as copter:
        settings = Settings(out_dir=tmp / "out", images_dir=images, prior_roads=prior, copter_url=copter.url,
                            rover_url=f"tcp:127.0.0.1:{rover.port}", rover_start_lonlat=START_LONLAT,
                            rover_goal_lonlat=GOAL_LONLAT, fly_survey=False, drive_rover=False, api_port=0,
                            poll_interval_s=0.1, telemetry_interval_s=0.2, outputs_every_frames=1,
                            outputs_min_interval_s=0.5, connect_timeout_s=10.0, retry_delay_s=0.5)
        daemon = Daemon(settings)
        loop = asyncio.new_event_loop()
        thread = threading.Thread(target=loop.run_until_complete, args=(daemon.run(),), daemon=True)
        thread.start()
        try:
            deadline = time.monotonic() + 30
            while getattr(daemon, "api_url", None) is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert daemon.api_url, "the daemon's API did not start"
            yield Run(daemon.api_url, good, prior, rover, settings.out_dir)
        finally:
            loop.call_soon_threadsafe(daemon.stop)
            thread.join(30)
            loop.close()
            rover.close()


def _processed_good(st: dict) -> int:
    """Good frames placed, or skipped as redundant (the four overlap heavily: a loaded machine sheds
    some, and says so in ``skipped_redundant``)."""
    return st["pipeline"]["images_ingested"] + st["pipeline"]["skipped_redundant"]


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_each_bad_image_is_counted_and_named(run, name):
    _, field, words = BAD_FILES[name]
    prefix = f"image {name} rejected: {field}: "
    st = run.wait(lambda s: any(n.startswith(prefix) for n in s["notes"]), f"a note on {name}")
    note = next(n for n in st["notes"] if n.startswith(prefix))
    assert words in note, note
    reasons = st["pipeline"]["images_rejected_by_reason"]
    assert any(r.startswith(f"{field}: ") for r in reasons), reasons
    kept = run.out / "quarantine" / f"{name}.reason.txt"
    assert kept.is_file() and name in kept.read_text() and field in kept.read_text()


def test_good_frames_are_still_placed_after_the_bad_ones(run):
    st = run.wait(lambda s: _processed_good(s) >= len(run.good)
                  and s["pipeline"]["images_rejected"] >= len(BAD_FILES), "the good frames")
    assert _processed_good(st) == len(run.good) and st["pipeline"]["images_ingested"] >= 1
    assert st["pipeline"]["images_rejected"] == len(BAD_FILES) + 1  # and notes.png, of a type not ingested
    st = run.wait(lambda s: "mosaic.png" in s["artifacts"], "mosaic.png")
    png = httpx.get(f"{run.url}/mosaic.png", timeout=5).content
    assert cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR) is not None


def test_a_malformed_prior_road_file_fails_the_survey_with_its_name(run):
    st = run.wait(lambda s: s["pipeline"]["survey_status"] == "failed", "the survey to fail on the prior file")
    assert str(run.prior) in st["pipeline"]["last_error"]
    assert "coordinates" in st["pipeline"]["last_error"]  # the field that is wrong
    assert any(n.startswith("survey failed: ") and str(run.prior) in n for n in st["notes"])


@pytest.mark.slow
def test_bad_mavlink_frames_are_counted_and_the_link_kept(run):
    st = run.wait(lambda s: s["vehicles"].get("rover", {}).get("link", {}).get("connected")
                  and any("rover link" in n and "bad CRC" in n and "unknown message ids" in n for n in s["notes"]),
                  "the rover link with dropped frames noted")
    note = next(n for n in st["notes"] if "rover link" in n and "bad CRC" in n)
    assert f"127.0.0.1:{run.rover.port}" in note
    time.sleep(1.0)
    st = run.status()
    assert st["vehicles"]["rover"]["link"]["connected"]  # still up after more junk
    assert run.rover.sent["bad_crc"] >= 5 and run.rover.sent["heartbeat"] >= 5
    assert st["vehicles"]["copter"]["link"]["connected"]


def test_a_second_file_under_a_placed_name_is_reported(run):
    run.wait(lambda s: _processed_good(s) >= len(run.good), "the good frames")
    first = run.good[0]
    folder = run.out.parent / "images"
    (folder / first).write_bytes(_with_gps(46.843, -91.993, 260.0))  # e.g. the camera counter restarted
    st = run.wait(lambda s: any(first in n for n in s["notes"] if "rejected" in n or "duplicate" in n),
                  f"a note on the second {first}", timeout=5.0)
    assert _processed_good(st) == len(run.good)


def test_an_image_of_an_unsupported_type_is_reported(run):
    run.wait(lambda s: s["pipeline"]["images_rejected"] >= len(BAD_FILES), "the bad files")
    st = run.wait(lambda s: any("notes.png" in n for n in s["notes"]), "a note on notes.png", timeout=5.0)
    assert st["pipeline"]["images_pending"] == 0


def test_the_api_answered_throughout(run):
    for path in ("/status", "/vehicles", "/missions", "/overlay.json", "/dashboard"):
        assert httpx.get(f"{run.url}{path}", timeout=5).status_code == 200, path


# ----------------------------------------------------------------------------- bad files for the CLI
@pytest.mark.parametrize(("text", "words"), [
    ('{"api_port": 8080,\n "copter_url": }', ["gcs.json", "invalid JSON at line 2"]),
    ('{"no_such_setting": 1}', ["gcs.json", "'no_such_setting'", "unknown setting"]),
    ('{"overlap": 1.5}', ["gcs.json", "'overlap'", "fraction"]),
    ('{"api_cors_origins": "http://x"}', ["gcs.json", "'api_cors_origins'", "list of non-empty strings"]),
    ('[1, 2]', ["gcs.json", "expected a JSON object"]),
])
def test_malformed_settings_file(tmp_path, capsys, text, words):
    cfg = tmp_path / "gcs.json"
    cfg.write_text(text)
    assert gcs_main(["run", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err


@pytest.mark.parametrize(("name", "text", "words"), [
    ("a.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3\t149.1\n", ["a.waypoints:2:", "12 tab-separated"]),
    ("b.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\tnorth\t149.1\t584\t1\n",
     ["b.waypoints:2:", "x/lat", "'north'"]),
    ("c.waypoints", "hello\n", ["c.waypoints", "QGC WPL"]),
    ("d.plan", '{"fileType": "Plan", "mission": {"items": [', ["d.plan"]),
    ("e.plan", '{"fileType": "Plan", "mission": {"items": "x"}}', ["e.plan", "field mission."]),
])
def test_malformed_mission_file(tmp_path, capsys, name, text, words):
    src = tmp_path / name
    src.write_text(text)
    assert gcs_main(["mission", "convert", str(src), str(tmp_path / "out.plan")]) != 0
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "out.plan").exists()


@pytest.mark.parametrize(("name", "text", "words"), [
    ("roads.geojson", '{"type": "FeatureCollection", "features": [', ["roads.geojson", "invalid JSON"]),
    ("lines.geojson", json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[1, 2]]}}]}),
     ["lines.geojson", "features[0]", "LineString"]),
    ("map.osm", "<osm><way id='1'><nd ref='1'/>", ["map.osm", "OSM"]),
])
def test_malformed_road_file(tmp_path, capsys, name, text, words):
    src = tmp_path / name
    src.write_text(text)
    code = gcs_main(["plan", "--roads", str(src), "--start", "46.8426,-91.994", "--goal", "46.844,-91.99",
                     "--out", str(tmp_path / "plan")])
    assert code != 0
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
