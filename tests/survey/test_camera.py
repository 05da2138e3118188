"""Camera math against the reference vectors (protocol.md §4, QGC's CameraCalc test)."""

from __future__ import annotations

import pytest

from gcs.survey.camera import (
    CAMERAS,
    SITL_CAMERA,
    Camera,
    altitude_for_gsd,
    camera_by_name,
    custom_camera,
    gsd_cm,
    survey_geometry,
)

P4P = Camera("ODM vector", 13.2, 8.8, 8.8, 5472, 3648)


def test_gsd_matches_odm_doctest_vector():
    # ODM opendm/gsd.py: Sw 13.2 mm, H 100 m, f 8.8 mm, Iw 5472 px -> 2.74 cm/px
    assert round(gsd_cm(P4P, 100.0), 2) == 2.74


def test_trigger_and_lane_spacing_match_worked_example():
    g = survey_geometry(P4P, alt_m=100.0, overlap=0.75, sidelap=0.70, speed_m_s=5.0)
    assert g.footprint_across_m == pytest.approx(150.0, abs=1e-6)
    assert g.footprint_along_m == pytest.approx(100.0, abs=1e-6)
    assert g.trigger_distance_m == pytest.approx(25.0, abs=1e-6)
    assert g.lane_spacing_m == pytest.approx(45.0, abs=1e-6)
    assert g.shot_interval_s == pytest.approx(5.0, abs=1e-9)


def test_qgc_sony_a6000_vector():
    # QGC CameraCalc unit test: a6000 16 mm at 120 m, 70 % / 70 %, 10 m/s
    cam = camera_by_name("Sony a6000 16mm")
    g = survey_geometry(cam, alt_m=120.0, overlap=0.70, sidelap=0.70, speed_m_s=10.0)
    assert g.gsd_cm == pytest.approx(2.9375, abs=1e-9)
    assert g.footprint_across_m == pytest.approx(176.25, abs=1e-9)
    assert g.footprint_along_m == pytest.approx(117.5, abs=1e-9)
    assert g.lane_spacing_m == pytest.approx(52.875, abs=1e-9)
    assert g.trigger_distance_m == pytest.approx(35.25, abs=1e-9)
    assert g.shot_interval_s == pytest.approx(3.525, abs=1e-9)
    assert g.warnings == ()


def test_warns_when_shots_come_faster_than_the_camera_can():
    cam = camera_by_name("Sony a6000 16mm")  # min interval 2 s
    g = survey_geometry(cam, alt_m=120.0, overlap=0.70, sidelap=0.70, speed_m_s=20.0)  # 1.76 s
    assert len(g.warnings) == 1 and "minimum interval" in g.warnings[0]


def test_altitude_for_gsd_inverts_the_vector():
    assert altitude_for_gsd(P4P, 2.7412280701754383) == pytest.approx(100.0, abs=1e-9)


def test_portrait_swaps_the_footprint_axes():
    portrait = Camera("p", 13.2, 8.8, 8.8, 5472, 3648, landscape=False)
    g = survey_geometry(portrait, alt_m=100.0, overlap=0.75, sidelap=0.70)
    assert g.trigger_distance_m == pytest.approx(150.0 * 0.25)
    assert g.lane_spacing_m == pytest.approx(100.0 * 0.30)


def test_database_and_lookup():
    assert {"DJI FC300S", "DJI FC6310", "Sony RX100 II", "Sony a6000 16mm", "MicaSense RedEdge",
            "GoPro Hero 4"} <= set(CAMERAS)
    assert camera_by_name("dji fc6310").focal_mm == 8.8
    assert camera_by_name("phantom3").name == "DJI FC300S"
    with pytest.raises(KeyError, match="known:"):
        camera_by_name("Hasselblad 500C")
    cam = custom_camera((6.17, 4.55), 4.5, (640, 480))
    assert (cam.image_w_px, cam.image_h_px) == (640, 480)


def test_sitl_camera_is_the_simulators():
    cam = camera_by_name("sitl")
    try:
        from sitl.camera import CameraModel
    except ImportError:
        ref = (SITL_CAMERA.sensor_w_mm, SITL_CAMERA.sensor_h_mm, SITL_CAMERA.focal_mm, 640, 480)
    else:
        m = CameraModel()
        ref = (m.sensor_w_mm, m.sensor_h_mm, m.focal_mm, m.width_px, m.height_px)
    assert (cam.sensor_w_mm, cam.sensor_h_mm, cam.focal_mm, cam.image_w_px, cam.image_h_px) == ref
    assert (cam.image_w_px, cam.image_h_px, cam.sensor_w_mm, cam.focal_mm) == (640, 480, 6.17, 4.5)
    # 6.17 mm / 4.5 mm at 60 m -> 82.27 m across; 480 px at 12.854 cm/px -> 61.7 m along
    g = survey_geometry(cam, alt_m=60.0, overlap=0.5, sidelap=0.3)
    assert g.footprint_across_m == pytest.approx(6.17 * 60 / 4.5)
    assert g.footprint_along_m == pytest.approx(480 * 0.1285417, rel=1e-5)


@pytest.mark.parametrize("kwargs, match", [
    (dict(overlap=1.0), "overlap"), (dict(overlap=50), "overlap"), (dict(sidelap=-0.1), "sidelap"),
    (dict(speed_m_s=0.0), "speed"), (dict(alt_m=0.0), "alt_m"),
])
def test_bad_inputs_name_the_parameter(kwargs, match):
    args = dict(alt_m=60.0) | kwargs
    with pytest.raises(ValueError, match=match):
        survey_geometry(P4P, **args)


def test_camera_rejects_non_positive_sizes():
    with pytest.raises(ValueError, match="focal_mm"):
        Camera("bad", 6.0, 4.0, 0.0, 640, 480)
