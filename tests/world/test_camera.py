"""Camera geometry (the INTERFACES.md §3 convention) and rendered frames against the ortho."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from pyproj import Geod, Transformer

from sitl.camera import CaptureEvent, TriggeredCamera
from sitl.camera.model import CameraModel, ground_homography

GEOD = Geod(ellps="WGS84")


def _px(world, lon, lat):
    tr = Transformer.from_crs("EPSG:4326", f"EPSG:{world.epsg}", always_xy=True)
    e, n = tr.transform(lon, lat)
    inv = np.linalg.inv(np.asarray(world.meta["ortho_px_to_crs"], float))
    p = inv @ [e, n, 1.0]
    return p[:2] / p[2]


def _project(h, xy):
    p = h @ [xy[0], xy[1], 1.0]
    return p[:2] / p[2]


@pytest.mark.parametrize(
    "roll,pitch,yaw,north10_expect,below_expect",
    [
        # nadir, yaw 0: north is up; the point below is the principal point
        (0.0, 0.0, 0.0, lambda c, f: (c[0], c[1] - f), lambda c, f: c),  # square pixels: fx = fy
        # facing east: north is to the left
        (0.0, 0.0, 90.0, lambda c, f: (c[0] - f, c[1]), lambda c, f: c),
        # facing south: north is down
        (0.0, 0.0, 180.0, lambda c, f: (c[0], c[1] + f), lambda c, f: c),
    ],
)
def test_homography_follows_the_attitude_convention(small_world, roll, pitch, yaw, north10_expect, below_expect):
    cam = CameraModel()
    lat, lon, h_m = small_world.meta["origin_lat_deg"], small_world.meta["origin_lon_deg"], 50.0
    h = ground_homography(cam, small_world.georef, lon, lat, h_m, roll, pitch, yaw)
    c = ((cam.width_px - 1) / 2, (cam.height_px - 1) / 2)
    f10 = 10.0 * cam.fx_px / h_m  # 10 m on the ground, in pixels
    lon_n, lat_n, _ = GEOD.fwd(lon, lat, 0.0, 10.0)  # 10 m true north
    assert tuple(_project(h, _px(small_world, lon, lat))) == pytest.approx(below_expect(c, f10), abs=0.02)
    assert tuple(_project(h, _px(small_world, lon_n, lat_n))) == pytest.approx(north10_expect(c, f10), abs=0.05)


def test_roll_and_pitch_tilt_the_strapped_camera(small_world):
    cam = CameraModel()
    lat, lon = small_world.meta["origin_lat_deg"], small_world.meta["origin_lon_deg"]
    below = _px(small_world, lon, lat)
    c = ((cam.width_px - 1) / 2, (cam.height_px - 1) / 2)
    # right wing down: the camera looks left of track, so the point below moves right in the image
    h = ground_homography(cam, small_world.georef, lon, lat, 50.0, 10.0, 0.0, 0.0)
    assert tuple(_project(h, below)) == pytest.approx((c[0] + cam.fx_px * math.tan(math.radians(10)), c[1]), abs=0.05)
    # nose up: the camera looks ahead, so the point below moves down in the image
    h = ground_homography(cam, small_world.georef, lon, lat, 50.0, 0.0, 8.0, 0.0)
    assert tuple(_project(h, below)) == pytest.approx((c[0], c[1] + cam.fy_px * math.tan(math.radians(8))), abs=0.05)


def _ncc(a, b, mask):
    a = a[mask].astype(float)
    b = b[mask].astype(float)
    a -= a.mean()
    b -= b.mean()
    return float((a * b).sum() / math.sqrt((a * a).sum() * (b * b).sum()))


def _warp_back_ncc(world, img, h, shift_px=0.0):
    """Warp the frame back onto the ortho with the (optionally shifted) truth homography."""
    t = np.array([[1, 0, shift_px], [0, 1, 0], [0, 0, 1.0]])
    hw, ww = world.ortho.shape[:2]
    back = cv2.warpPerspective(img, np.linalg.inv(h @ t), (ww, hw), flags=cv2.INTER_LINEAR)
    valid = cv2.warpPerspective(np.full(img.shape[:2], 255, np.uint8), np.linalg.inv(h @ t), (ww, hw),
                                flags=cv2.INTER_NEAREST) > 0
    valid = cv2.erode(valid.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    g1 = cv2.GaussianBlur(cv2.cvtColor(back, cv2.COLOR_RGB2GRAY), (0, 0), 1.5)
    g2 = cv2.GaussianBlur(cv2.cvtColor(world.ortho, cv2.COLOR_RGB2GRAY), (0, 0), 1.5)
    return _ncc(g1, g2, valid), int(valid.sum())


@pytest.mark.parametrize(
    "alt_m,roll,pitch,yaw",
    [(50.0, 0.0, 0.0, 0.0), (50.0, 8.0, -6.0, 37.0), (70.0, -4.0, 5.0, 211.0), (190.0, 2.0, 1.0, 120.0)],
)
def test_rendered_frame_matches_the_ortho_under_the_true_homography(small_world, tmp_path, alt_m, roll, pitch, yaw):
    cam = TriggeredCamera(small_world, tmp_path / "images", seed=3)
    m = small_world.meta
    ev = CaptureEvent(1, 0, m["origin_lat_deg"] + 0.0001, m["origin_lon_deg"] - 0.0002,
                      m["ground_alt_m"] + alt_m, alt_m, roll, pitch, yaw)
    path = cam.capture(ev)
    truth = json.loads((tmp_path / "truth" / "IMG_00001.json").read_text())
    h = np.asarray(truth["H_ortho_to_image"], float)
    if alt_m > 150:
        assert truth["pyramid_level"] >= 1  # the coarse view comes from a pyramid level
    img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert img.shape == (480, 640, 3)
    ncc, n = _warp_back_ncc(small_world, img, h)
    ncc_off, _ = _warp_back_ncc(small_world, img, h, shift_px=4.0)
    assert n > 10_000
    assert ncc > 0.9, ncc
    assert ncc - ncc_off > 0.05, (ncc, ncc_off)  # the comparison is sensitive to a 4 px error


def test_outside_the_world_and_on_the_ground_still_give_an_image(small_world, tmp_path):
    cam = TriggeredCamera(small_world, tmp_path / "images", seed=0)
    m = small_world.meta
    far = cam.capture(CaptureEvent(7, 0, m["origin_lat_deg"] + 0.05, m["origin_lon_deg"], 700.0, 60.0, 0, 0, 0))
    img = cv2.imread(str(far))
    assert img is not None and img.reshape(-1, 3).std(axis=0).max() < 8  # fill colour + vignette + noise
    low = cam.capture(CaptureEvent(8, 0, m["origin_lat_deg"], m["origin_lon_deg"], 584.0, 0.0, 0, 0, 0))
    assert low.name == "IMG_00008.jpg"
    assert json.loads((tmp_path / "truth" / "IMG_00008.json").read_text())["alt_agl_m"] == 1.0


def test_noise_depends_only_on_seed_and_index(small_world, tmp_path):
    m = small_world.meta
    ev = CaptureEvent(5, 0, m["origin_lat_deg"], m["origin_lon_deg"], 634.0, 50.0, 1, 2, 3)
    a = TriggeredCamera(small_world, tmp_path / "a", seed=1).render(ev)[0]
    b = TriggeredCamera(small_world, tmp_path / "b", seed=1).render(ev)[0]
    c = TriggeredCamera(small_world, tmp_path / "c", seed=2).render(ev)[0]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
