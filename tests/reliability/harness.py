"""Whole-mission fault harness: a small sitl world, ``python -m sitl`` copter and rover subprocesses
and ``gcs run`` as a subprocess against them (killed with SIGKILL, restarted, cut off, ...).

Shared by the tests in this folder and ``bench/faults.py``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pathlib
import re
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import httpx

from tests.helpers.sitl_proc import REPO, SitlProcess, start_sitl

#: The world every fault scenario flies (small: a survey of about a minute at speedup 10).
WORLD_SIZE_M = (300.0, 200.0)
#: Survey height: high enough that the small world takes a few dozen pictures, not hundreds.
SURVEY_ALT_M = 100.0
WORLD_SEED = 3


def make_world(tmp: pathlib.Path) -> tuple[pathlib.Path, dict[str, Any]]:
    """A ``python -m sitl world`` folder of :data:`WORLD_SIZE_M` and its ``world.json``."""
    from sitl.world import generate_world

    w = tmp / "world"
    if (w / "world.json").is_file():
        return w, json.loads((w / "world.json").read_text())
    meta = generate_world(w, seed=WORLD_SEED, size_m=WORLD_SIZE_M, gsd_m=0.2, blockages=1)
    return w, meta


@dataclasses.dataclass
class Vehicles:
    """The running copter and rover simulators."""

    copter: SitlProcess
    rover: SitlProcess
    images: pathlib.Path


@contextlib.contextmanager
def vehicles(tmp: pathlib.Path, world: pathlib.Path, meta: dict[str, Any], *, speedup: float = 10.0,
             copter_extra: Sequence[str] = (), rover_extra: Sequence[str] = ()) -> Iterator[Vehicles]:
    """Start the copter (world camera writing into ``tmp/images``) and the rover at their homes."""
    images = tmp / "images"
    images.mkdir(exist_ok=True)
    parm = REPO / "missions" / "copter_camera.parm"
    home, start, ground = meta["home"], meta["rover_start"], meta["ground_alt_m"]
    copter_args = ["--home", f"{home['lat_deg']},{home['lon_deg']},{ground},0", "--defaults", str(parm),
                   "--world", str(world), "--images", str(images), *copter_extra]
    rover_args = ["--sysid", "2", "--home", f"{start['lat_deg']},{start['lon_deg']},{ground},0", *rover_extra]
    with start_sitl("copter", speedup=speedup, extra=copter_args, log_dir=tmp) as copter, \
            start_sitl("rover", speedup=speedup, extra=rover_args, log_dir=tmp) as rover:
        yield Vehicles(copter, rover, images)


def _read_lines(stream: Any, lines: list[str]) -> None:
    for raw in iter(stream.readline, ""):
        lines.append(raw.rstrip())


class GcsRun:
    """One ``gcs run`` subprocess; ``url`` once its status API announced itself."""

    def __init__(self, args: Sequence[str], *, log: pathlib.Path | None = None):
        self.args = list(args)
        self.lines: list[str] = []
        self.proc = subprocess.Popen([sys.executable, "-m", "gcs", "run", *self.args], cwd=REPO,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=_read_lines, args=(self.proc.stderr, self.lines), daemon=True)
        self._reader.start()
        self.log = log
        self.url: str | None = None

    def wait_url(self, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for ln in list(self.lines):
                m = re.search(r"status API: (http://\S+)/status", ln)
                if m:
                    self.url = m.group(1)
                    return self.url
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError("gcs run did not announce its API:\n" + self.tail())

    def status(self) -> dict[str, Any]:
        assert self.url is not None
        return httpx.get(f"{self.url}/status", timeout=15).json()

    def wait(self, pred: Callable[[dict[str, Any]], bool], timeout: float, what: str) -> dict[str, Any]:
        """Poll ``/status`` until ``pred`` holds; AssertionError naming ``what`` otherwise."""
        deadline = time.monotonic() + timeout
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"gcs run exited ({self.proc.returncode}) waiting for {what}:\n{self.tail()}")
            with contextlib.suppress(httpx.HTTPError):
                st = self.status()
                if pred(st):
                    return st
            time.sleep(0.2)
        raise AssertionError(f"timeout waiting for {what}: {json.dumps(st.get('pipeline'))}\n{self.tail()}")

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)
        self._save_log()

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._save_log()
        return self.proc.returncode

    def tail(self, n: int = 30) -> str:
        return "\n".join(self.lines[-n:])

    def _save_log(self) -> None:
        self._reader.join(2)
        if self.log is not None:
            with self.log.open("a") as fh:
                fh.write("\n".join(self.lines) + "\n----\n")


def gcs_args(world: pathlib.Path, v: Vehicles, out: pathlib.Path, *, copter_url: str | None = None,
             rover_url: str | None = None, extra: Sequence[str] = ()) -> list[str]:
    """``gcs run`` arguments for the fault scenarios."""
    return ["--world", str(world), "--copter", copter_url or v.copter.url, "--rover", rover_url or v.rover.url,
            "--images", str(v.images), "--out", str(out), "--api-port", "0", "--altitude-m", str(SURVEY_ALT_M), *extra]


# -- reading a run's results -----------------------------------------------------------------------

def journal_frames(out: pathlib.Path) -> list[tuple[str, str]]:
    """``(name, status)`` of every frame in ``out/state.sqlite``, in order (read-only)."""
    con = sqlite3.connect(f"file:{out / 'state.sqlite'}?mode=ro", uri=True)
    try:
        return [(n, s) for n, s in con.execute("SELECT name, status FROM frames ORDER BY id")]
    finally:
        con.close()


def journal_notes(out: pathlib.Path) -> list[str]:
    con = sqlite3.connect(f"file:{out / 'state.sqlite'}?mode=ro", uri=True)
    try:
        return [t for (t,) in con.execute("SELECT text FROM notes ORDER BY id")]
    finally:
        con.close()


def image_names(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg"))


def settled(st: dict[str, Any]) -> bool:
    """Survey finished, every image processed and a route planned on the map."""
    p = st["pipeline"]
    return (p["survey_status"] in ("done", "complete") and p["images_pending"] == 0
            and p["route_status"] in ("exact", "approximate", "uploaded", "driving", "arrived"))


def env_speedup(default: float = 10.0) -> float:
    return float(os.environ.get("GCS_FAULT_SPEEDUP", default))


# -- an uninterrupted reference and the comparison -------------------------------------------------

def reference_run(world: pathlib.Path, images: pathlib.Path, order: Sequence[str], out: pathlib.Path,
                  start_lonlat: tuple[float, float]) -> None:
    """The same pipeline over the same images in the same order, in one go (no daemon, no crash):
    writes ``roads.geojson`` and ``route.geojson`` into ``out``."""
    from gcs.daemon import DefaultStages, route_geojson
    from gcs.settings import Settings

    out.mkdir(parents=True, exist_ok=True)
    s = Settings.for_world(world, out_dir=out, images_dir=images, survey_alt_m=SURVEY_ALT_M)
    stages = DefaultStages(s)
    pipe = stages._pipeline()
    for name in order:
        pipe.process(name, (images / name).read_bytes())
    _, _, snap = stages.write_outputs(out)
    assert snap is not None, "reference run: no road snapshot"
    plan = stages.plan_route(snap, start_lonlat, s.rover_goal_lonlat)
    (out / "route.geojson").write_text(json.dumps(route_geojson(plan, goal_lonlat=s.rover_goal_lonlat)))


def _stretch_states(path: pathlib.Path) -> dict[tuple[int, int], str]:
    doc = json.loads(path.read_text())
    return {(f["properties"]["stretch"], f["properties"].get("seq", 0)): f["properties"]["state"]
            for f in doc["features"] if f["properties"].get("kind") == "stretch"}


def _centreline_km(path: pathlib.Path) -> float:
    doc = json.loads(path.read_text())
    return sum(f["properties"].get("length_m", 0.0) for f in doc["features"]
               if f["properties"].get("kind") == "centreline") / 1000.0


def _route_line(path: pathlib.Path) -> Any:
    import shapely.geometry

    doc = json.loads(path.read_text())
    for f in doc["features"]:
        if f["properties"].get("kind") == "route":
            return shapely.geometry.shape(f["geometry"]), f["properties"].get("status")
    return None, None


def compare_outputs(a: pathlib.Path, b: pathlib.Path) -> dict[str, Any]:
    """How far run ``a``'s road map and route are from run ``b``'s.

    Returns ``stretch_agree`` (share of prior stretches with the same passable/blocked/unknown
    verdict) and ``stretches_differ`` (those that do not), ``centreline_ratio`` (detected centreline
    km, a / b), ``route_hausdorff_m``, ``route_first_half_hausdorff_m`` (over the first half of the
    shorter route, on both) and ``route_length_ratio`` (None when either has no route) and both
    route statuses.
    """
    import math

    sa, sb = _stretch_states(a / "roads.geojson"), _stretch_states(b / "roads.geojson")
    keys = set(sa) | set(sb)
    agree = sum(sa.get(k) == sb.get(k) for k in keys) / max(1, len(keys))
    ka, kb = _centreline_km(a / "roads.geojson"), _centreline_km(b / "roads.geojson")
    (ra, sta), (rb, stb) = _route_line(a / "route.geojson"), _route_line(b / "route.geojson")
    haus = length = None
    if ra is not None and rb is not None:
        lat = ra.coords[0][1]
        m_per_deg = 111_320.0
        kx = math.cos(math.radians(lat))
        import shapely.affinity

        pa = shapely.affinity.scale(ra, xfact=kx * m_per_deg, yfact=m_per_deg, origin=(0, 0))
        pb = shapely.affinity.scale(rb, xfact=kx * m_per_deg, yfact=m_per_deg, origin=(0, 0))
        haus = float(pa.hausdorff_distance(pb))
        length = float(pa.length / max(pb.length, 1e-9))
        import shapely.ops

        half = min(pa.length, pb.length) / 2  # the way both set out on: the first half of the shorter
        first = float(shapely.ops.substring(pa, 0, half).hausdorff_distance(shapely.ops.substring(pb, 0, half)))
    differ = sorted(k for k in keys if sa.get(k) != sb.get(k))
    return {"stretch_agree": agree, "stretches": len(keys), "centreline_ratio": ka / max(kb, 1e-9),
            "route_hausdorff_m": haus, "route_length_ratio": length, "route_status": (sta, stb),
            "route_first_half_hausdorff_m": first if haus is not None else None, "stretches_differ": differ}
