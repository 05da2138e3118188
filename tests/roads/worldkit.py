"""Synthetic-world helpers for the road tests and bench: render a small survey, frame truth, fuse.

Uses engineer C's ``sitl.world`` / ``sitl.camera.sequence`` (INTERFACES.md §4). Truth is read from
the world's ``roads_truth.png`` warped with each frame's ``H_ortho_to_image``; nothing here
is computed by the code under test.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import cv2
import numpy as np

from gcs.geo.georef import GeoReference
from gcs.roads.vectorize import prior_lines_px


@dataclasses.dataclass(frozen=True)
class WorldFrame:
    """A rendered frame with its truth road mask and prior raster in frame pixels."""

    name: str
    image_bgr: np.ndarray
    H_img_to_ortho: np.ndarray
    truth: np.ndarray
    prior: np.ndarray
    footprint: np.ndarray  # frame pixels that see the world


@dataclasses.dataclass(frozen=True)
class WorldSurvey:
    """A world plus a rendered survey of it."""

    world_dir: pathlib.Path
    truth: np.ndarray  # ortho px, bool
    prior_lines: list[tuple[np.ndarray, float]]  # ortho px, width_m
    gsd_m: float
    georef: GeoReference
    rover_start_px: tuple[float, float]
    frames: list[WorldFrame]


def make_survey(out: pathlib.Path, *, seed: int, size_m: tuple[float, float], passes: int = 2,
                altitude_m: float = 60.0, spacing_m: float = 20.0, blockages: int = 2) -> WorldSurvey:
    """Generate a world and render a lawnmower survey over it (``passes`` east-west lines)."""
    from sitl.camera import render_sequence
    from sitl.world import generate_world, load_world

    wdir = out / "world"
    meta = generate_world(wdir, seed=seed, size_m=size_m, gsd_m=0.1, blockages=blockages)
    world = load_world(wdir)
    w_px, h_px = meta["size_px"]
    route = []
    for i in range(passes):
        yy = h_px * (i + 1) / (passes + 1)
        xs = (0.12 * w_px, 0.88 * w_px) if i % 2 == 0 else (0.88 * w_px, 0.12 * w_px)
        for xx in xs:
            lon, lat = world.px_to_lonlat(xx, yy)
            route.append((float(lat), float(lon)))
    render_sequence(wdir, route, out / "frames", spacing_m=spacing_m, altitude_m=altitude_m, seed=seed)
    return load_survey(wdir, out / "frames")


def load_survey(world_dir: pathlib.Path, frames_dir: pathlib.Path) -> WorldSurvey:
    """Read a world folder and a rendered frames folder (``images/`` + ``truth/``)."""
    meta = json.loads((world_dir / "world.json").read_text())
    georef = GeoReference.from_matrix(int(meta["epsg"]), meta["ortho_px_to_crs"],
                                      width=meta["size_px"][0], height=meta["size_px"][1])
    truth = cv2.imread(str(world_dir / "roads_truth.png"), cv2.IMREAD_GRAYSCALE) >= 128
    gsd = float(meta["gsd_m"])
    lines = prior_lines_px(json.loads((world_dir / "prior_roads.geojson").read_text()), georef)
    prior = np.zeros(truth.shape, np.uint8)
    for xy, width_m in lines:
        cv2.polylines(prior, [np.round(xy).astype(np.int32).reshape(-1, 1, 2)], False, 1,
                      thickness=max(1, int(round(width_m / gsd))))
    rs = meta["rover_start"]
    sx, sy = georef.lonlat_to_pixel(rs["lon_deg"], rs["lat_deg"])
    frames = []
    for tpath in sorted((frames_dir / "truth").glob("IMG_*.json")):
        t = json.loads(tpath.read_text())
        img = cv2.imread(str(frames_dir / "images" / t["image"]), cv2.IMREAD_COLOR)
        h_o2i = np.asarray(t["H_ortho_to_image"], float)
        w, h = img.shape[1], img.shape[0]
        frames.append(WorldFrame(t["image"], img, np.linalg.inv(h_o2i), _warp(truth, h_o2i, (w, h)),
                                 _warp(prior, h_o2i, (w, h)), _warp(np.ones(truth.shape, bool), h_o2i, (w, h))))
    return WorldSurvey(world_dir, truth, lines, gsd, georef, (float(sx), float(sy)), frames)


def _warp(a: np.ndarray, h_o2i: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    return cv2.warpPerspective(a.astype(np.uint8), h_o2i, size, flags=cv2.INTER_NEAREST,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def frame_seed(f: WorldFrame) -> tuple[int, int] | None:
    """Deterministic seed from the frame's truth (max of the distance transform)."""
    from gcs.roads.metrics import seed_from_mask

    return seed_from_mask(f.truth)


def fuse_survey(survey: WorldSurvey, mapper) -> tuple[np.ndarray, np.ndarray]:
    """Run every frame through a RoadMapper in the ortho pixel frame; return (road, seen) over the ortho.

    Seeds: the rover start where a frame sees it; the prior network via ``set_prior_px``.
    """
    mapper.set_prior_px(survey.prior_lines, survey.gsd_m)
    sx, sy = survey.rover_start_px
    for f in survey.frames:
        q = np.linalg.inv(f.H_img_to_ortho) @ np.array([sx, sy, 1.0])
        seeds = [(q[0] / q[2], q[1] / q[2])]
        mapper.add_frame(f.image_bgr, f.H_img_to_ortho, seeds_px=seeds)
    h, w = survey.truth.shape
    return mapper.raster((0, 0, w, h)), mapper.seen((0, 0, w, h)) > 0


def blockage_cuts(survey: WorldSurvey, road: np.ndarray, seen: np.ndarray, *, margin_m: float = 4.0,
                  window_m: float = 15.0) -> list[tuple[str, bool, bool]]:
    """For each blockage on a prior road: ``(kind, seen, cut)``.

    ``cut`` is True when the map has no road path across it: the prior centreline points
    ``margin_m`` before and after the blockage polygon are not in one 8-connected road
    component of a window ``window_m`` around the polygon (or are not road at all).
    """
    out = []
    for f in json.loads((survey.world_dir / "blockages.geojson").read_text()).get("features", []):
        g = f["geometry"]
        if g["type"] != "Polygon":
            continue
        a = np.asarray(g["coordinates"][0], float)
        x, y = survey.georef.lonlat_to_pixel(a[:, 0], a[:, 1])
        poly = np.zeros(survey.truth.shape, np.uint8)
        cv2.fillPoly(poly, [np.round(np.stack([x, y], -1)).astype(np.int32).reshape(-1, 1, 2)], 1)
        m_px = margin_m / survey.gsd_m
        w_px = window_m / survey.gsd_m
        h_img, w_img = road.shape
        x0, x1 = int(max(0, x.min() - w_px)), int(min(w_img, x.max() + w_px))
        y0, y1 = int(max(0, y.min() - w_px)), int(min(h_img, y.max() + w_px))
        _, lab = cv2.connectedComponents(road[y0:y1, x0:x1].astype(np.uint8), connectivity=8)
        for xy, _w in survey.prior_lines:
            pts = _dense(xy, 1.0)
            xi = np.clip(np.round(pts[:, 0]).astype(int), 0, w_img - 1)
            yi = np.clip(np.round(pts[:, 1]).astype(int), 0, h_img - 1)
            inside = np.flatnonzero(poly[yi, xi] > 0)
            if inside.size == 0:
                continue
            i0, i1 = int(inside[0] - m_px), int(inside[-1] + m_px)
            if i0 < 0 or i1 >= len(pts):
                continue
            ends = [(xi[i0], yi[i0]), (xi[i1], yi[i1])]
            was_seen = all(seen[yy, xx] for xx, yy in ends)
            labels = [lab[yy - y0, xx - x0] if (x0 <= xx < x1 and y0 <= yy < y1) else 0 for xx, yy in ends]
            cut = labels[0] == 0 or labels[1] == 0 or labels[0] != labels[1]
            out.append((str(f.get("properties", {}).get("kind", "?")), bool(was_seen), bool(cut)))
    return out


def _dense(xy: np.ndarray, step_px: float) -> np.ndarray:
    pts = [xy[0]]
    for a, b in zip(xy[:-1], xy[1:]):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_px)))
        pts.extend(a + (b - a) * t for t in np.arange(1, n + 1) / n)
    return np.asarray(pts)
