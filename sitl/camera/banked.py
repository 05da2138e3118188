"""A fixed-wing survey over a world: straight lines joined by banked turns, a picture all the way round.

A fixed-wing aircraft cannot stop and turn on the spot as a copter does: it banks into each turn,
and a camera strapped to it (no gimbal) then looks sideways, up to ``alt·tan(roll)`` off the
aircraft (58 m at 30° from 100 m), in perspective. :func:`banked_lawnmower` lays the flight out
(east-west lines, semicircle turns of the radius a coordinated turn at that speed and bank
takes, ``v² / (g·tan φ)``, the bank ramping in and out either side of each turn) and
:func:`render_flight` takes its pictures with the triggered camera, geotags and truth files as
every other sequence.

Coordinates are metres east (``x``) and south (``y``) of the world picture's top-left corner.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from collections.abc import Sequence

import numpy as np

from sitl.camera.camera import CaptureEvent, TriggeredCamera
from sitl.camera.render import BASE_TIME

__all__ = ["BankedPose", "banked_lawnmower", "render_flight", "turn_radius_m"]

G_M_S2 = 9.80665


@dataclasses.dataclass(frozen=True)
class BankedPose:
    """One picture of the flight: where (metres east/south of the picture's corner), heading, bank."""

    x_m: float
    y_m: float
    track_deg: float
    roll_deg: float


def turn_radius_m(speed_m_s: float, roll_deg: float) -> float:
    """Radius of a level coordinated turn at that speed and bank.

    Examples
    --------
    >>> round(turn_radius_m(12.0, 30.0), 1)
    25.4
    """
    return speed_m_s**2 / (G_M_S2 * math.tan(math.radians(roll_deg)))


def banked_lawnmower(*, x0_m: float, x1_m: float, first_y_m: float, lines: int, speed_m_s: float,
                     max_roll_deg: float, spacing_m: float, ramp_m: float = 15.0) -> list[BankedPose]:
    """East-west lines from ``x0_m`` to ``x1_m``, the first at ``first_y_m``, each next one a turn's
    diameter further south; right turns (+roll) at the east end, left turns (-roll) at the west.

    Examples
    --------
    >>> poses = banked_lawnmower(x0_m=0, x1_m=100, first_y_m=50, lines=2, speed_m_s=12, max_roll_deg=30,
    ...                          spacing_m=10)
    >>> max(p.roll_deg for p in poses), min(p.roll_deg for p in poses)
    (30.0, 0.0)
    >>> 24.0 < max(p.x_m for p in poses) - 100 <= 25.4   # the turn bulges a radius east of the line's end
    True
    """
    radius = turn_radius_m(speed_m_s, max_roll_deg)
    out: list[BankedPose] = []
    for i in range(lines):
        y = first_y_m + 2.0 * radius * i
        east, last = i % 2 == 0, i + 1 == lines
        xs = np.arange(x0_m, x1_m + 1e-6, spacing_m) if east else np.arange(x1_m, x0_m - 1e-6, -spacing_m)
        turn_e = not last if east else True  # a turn at the east end after this line or before it
        turn_w = (not last) if not east else i > 0
        for x in xs:
            near_e = max(0.0, 1.0 - (x1_m - x) / ramp_m)
            near_w = max(0.0, 1.0 - (x - x0_m) / ramp_m)
            roll = max_roll_deg * (near_e * turn_e - near_w * turn_w)
            out.append(BankedPose(float(x), y, 90.0 if east else 270.0, float(roll)))
        if last:
            continue
        cx, cy = (x1_m if east else x0_m), y + radius
        n = max(int(math.pi * radius / spacing_m), 2)
        for k in range(1, n):
            a = -math.pi / 2 + math.pi * k / n
            if east:  # east, then south, then west: clockwise, a right turn
                px, py = cx + radius * math.cos(a), cy + radius * math.sin(a)
                track, roll = math.degrees(math.atan2(-math.sin(a), -math.cos(a))) % 360.0, max_roll_deg
            else:  # west, then south, then east: a left turn
                px, py = cx - radius * math.cos(a), cy + radius * math.sin(a)
                track, roll = math.degrees(math.atan2(math.sin(a), -math.cos(a))) % 360.0, -max_roll_deg
            out.append(BankedPose(px, py, track, roll))
    return out


def render_flight(world_dir: str | pathlib.Path, poses: Sequence[BankedPose], out_dir: str | pathlib.Path, *,
                  altitude_m: float, speed_m_s: float, seed: int = 0, attitude_noise_deg: float = 1.0,
                  gps_noise_m: float = 0.0) -> list[pathlib.Path]:
    """Take the flight's pictures: ``OUT/images/IMG_%05d.jpg`` (EXIF GPS, XMP attitude) and ``OUT/truth``.

    ``attitude_noise_deg``: the bank and pitch wobble about the flight's own; ``gps_noise_m``: the
    standard deviation of the horizontal error put into the geotags only."""
    out = pathlib.Path(out_dir)
    tc = TriggeredCamera(world_dir, out / "images", seed=seed, truth_dir=out / "truth")
    meta = tc.world.meta
    gsd = float(meta["gsd_m"])
    h = np.asarray(meta["ortho_px_to_crs"], float)
    from sitl.world.geo import transformer

    to_ll = transformer(int(meta["epsg"]), 4326)
    rng = np.random.default_rng(seed)
    t, prev, paths = BASE_TIME.timestamp(), None, []
    for i, pose in enumerate(poses, start=1):
        e, n, _ = h @ [pose.x_m / gsd, pose.y_m / gsd, 1.0]
        lon, lat = to_ll.transform(e, n)
        if prev is not None:
            t += math.hypot(pose.x_m - prev.x_m, pose.y_m - prev.y_m) / speed_m_s
        prev = pose
        roll, pitch = rng.normal(0.0, attitude_noise_deg, 2) if attitude_noise_deg > 0 else (0.0, 0.0)
        ev = CaptureEvent(i, int(t * 1e6), float(lat), float(lon), tc.world.ground_alt_m + altitude_m, altitude_m,
                          float(pose.roll_deg + roll), float(pitch), float(pose.track_deg))
        de, dn = rng.normal(0.0, gps_noise_m, 2) if gps_noise_m > 0 else (0.0, 0.0)
        paths.append(tc.capture(ev, exif_offset_m=(float(de), float(dn))))
    return paths
