"""Intrinsics, nadir correction + geotag placement against an independent camera model, GPS-mesh fit."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.imagery.camera import Camera, CameraProfile, intrinsics_for, parse_camera_arg
from gcs.imagery.exif import GeoTag
from gcs.imagery.georef_fit import GeorefFitParams, fit_georeference
from gcs.imagery.nadir import apply_h, nadir_homography, nadir_to_global
from tests.imagery import synth


def test_intrinsics_from_exif_profile_and_35mm() -> None:
    fp = GeoTag(1.0, 1.0, focal_mm=4.0, focal_plane_px_per_mm=(125.0, 125.0), width_px=640, height_px=480)
    cam = intrinsics_for(fp, 640, 480)
    assert (cam.fx_px, cam.cx_px, cam.cy_px) == pytest.approx((500.0, 319.5, 239.5))
    assert intrinsics_for(fp, 320, 240).fx_px == pytest.approx(250.0)  # decoded smaller than EXIF says
    dji = GeoTag(1.0, 1.0, model="FC300S", focal_mm=3.61, focal35_mm=20.0)
    assert intrinsics_for(dji, 1600, 900).fx_px == pytest.approx(3.61 / 6.17 * 1600)
    f35 = GeoTag(1.0, 1.0, focal35_mm=20.0)
    assert intrinsics_for(f35, 1600, 1200).fx_px == pytest.approx(20.0 / 43.27 * 2000.0)
    given = Camera(800.0, 800.0, 400.0, 300.0, 800, 600)
    assert intrinsics_for(fp, 400, 300, camera=given).fx_px == pytest.approx(400.0)


def test_camera_argument_forms_and_error() -> None:
    assert isinstance(parse_camera_arg("fc300s"), CameraProfile)
    assert parse_camera_arg("500,500,320,240,640,480").fx_px == 500.0
    assert parse_camera_arg("sensor_mm:6.3").sensor_width_mm == 6.3
    with pytest.raises(ValueError, match="--camera"):
        parse_camera_arg("nonsense")


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (3.0, -2.0, 37.0), (-5.0, 4.0, 200.0), (1.0, 6.0, 271.0)])
def test_nadir_correction_and_placement_match_the_camera_model(ortho: synth.Ortho, rpy) -> None:
    """Raw pixel -> nadir -> global grid equals the truth pinhole's ground point (exact geotag)."""
    k = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    en = (ortho.e0_m + 100.0, ortho.n0_m - 80.0)
    h_truth = synth.h_ortho_to_image(ortho, k, en, 60.0, rpy)  # independent (scipy Rotation) model
    h = nadir_to_global(k, yaw_deg=rpy[2] + synth._grid_convergence_deg(ortho, en), alt_agl_m=60.0, east_m=en[0], north_m=en[1],
                        origin_en_m=(ortho.e0_m, ortho.n0_m), res_m_px=ortho.gsd_m) @ nadir_homography(k, rpy[0], rpy[1])
    pts = np.array([[0, 0], [639, 0], [639, 479], [0, 479], [320, 240], [100, 400]], float)
    np.testing.assert_allclose(apply_h(h, pts), apply_h(np.linalg.inv(h_truth), pts), atol=1e-6)


def test_nadir_homography_is_identity_without_tilt_and_keeps_yaw_out() -> None:
    k = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    assert np.allclose(nadir_homography(k, 0.0, 0.0), np.eye(3))
    # right wing down turns the belly (and the camera) to the left: the centre pixel saw ground to the left
    p = apply_h(nadir_homography(k, 5.0, 0.0), [[320, 240]])[0]
    assert p[0] < 320 and abs(p[1] - 240) < 1e-9


def _similarity(px, scale, theta_deg, e0, n0):
    t = np.radians(theta_deg)
    x, y = px[:, 0], px[:, 1]
    e = e0 + scale * (np.cos(t) * x + np.sin(t) * y)
    n = n0 + scale * (np.sin(t) * x - np.cos(t) * y)
    return np.column_stack([e, n])


def test_georef_fit_recovers_the_mesh_and_rejects_an_outlier() -> None:
    rng = np.random.default_rng(3)
    px = rng.uniform(0, 3000, (40, 2))
    en = _similarity(px, 0.12, 7.0, 500000.0, 5188000.0)
    noisy = en + rng.normal(0, 2.0, en.shape)
    noisy[5] += (60.0, -40.0)
    fit = fit_georeference(px, noisy, epsg=32615, width=3000, height=3000)
    assert not fit.inliers[5] and fit.inliers.sum() >= 36
    est = np.column_stack(fit.georef.pixel_to_crs(px[:, 0], px[:, 1]))
    assert np.sqrt(np.mean(np.sum((est - en) ** 2, 1))) < 1.0  # 40 points of 2 m noise average out
    assert 1.5 < fit.georef.residual_rms_m < 3.5  # the residual reports the GPS noise itself
    assert fit.georef.gsd_m == pytest.approx(0.12, rel=0.01) and fit.georef.model == "similarity"


@pytest.mark.parametrize(("model", "n"), [("similarity", 1), ("affine", 2), ("homography", 3)])
def test_georef_fit_needs_enough_points(model: str, n: int) -> None:
    with pytest.raises(ValueError, match="at least"):
        fit_georeference(np.zeros((n, 2)), np.zeros((n, 2)), epsg=32615, params=GeorefFitParams(model=model))


def test_the_tilt_of_an_oblique_frame_is_recovered_and_a_skew_is_not_taken_for_one() -> None:
    """fit_tilt splits a banked camera's homography into its tilt and a similarity; a distortion no
    camera tilt makes (a shear) leaves a misfit instead."""
    from gcs.imagery.geometry import fit_tilt
    from gcs.imagery.nadir import nadir_homography

    K = np.array([[466.8, 0.0, 319.5], [0.0, 466.8, 239.5], [0.0, 0.0, 1.0]])
    c, s = np.cos(np.radians(70.0)), np.sin(np.radians(70.0))
    S = np.array([[0.6 * c, -0.6 * s, 2000.0], [0.6 * s, 0.6 * c, 1500.0], [0.0, 0.0, 1.0]])
    for roll, pitch in ((30.0, 0.0), (-24.0, 8.0), (3.0, -2.0)):
        t = fit_tilt(S @ nadir_homography(K, roll, pitch), K, 640, 480)
        assert abs(t.roll_deg - roll) < 0.05 and abs(t.pitch_deg - pitch) < 0.05 and t.shape < 1e-4
        assert np.allclose(t.nadir_px, S[:2, :2] @ K[:2, 2] + S[:2, 2], atol=0.05)  # under the camera
    shear = S @ np.array([[1.0, 0.35, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    assert fit_tilt(shear, K, 640, 480).shape > 0.06
