"""Height and heading for frames whose tags lack them (no attitude, no height above take-off)."""

from __future__ import annotations

import io

import cv2
import numpy as np
import piexif
import pytest

from gcs.imagery.exif import GeoTag, parse_geotag
from gcs.imagery.predict import Prior, PriorParams, circular_median_deg
from tests.imagery import synth


def _tag(**kw) -> GeoTag:
    return GeoTag(46.84, -91.99, **kw)


def test_height_sources_in_order() -> None:
    p = Prior(PriorParams(default_agl_m=60.0))
    assert p.agl(_tag(alt_msl_m=300.0)) == (60.0, "assumed")
    p.observe_agl(_tag(alt_msl_m=300.0), 80.0)
    assert p.agl(_tag(alt_msl_m=302.0)) == (80.0, "previous frame's image scale")
    p.observe_agl(_tag(alt_msl_m=304.0), 82.0)  # two measured frames: the ground is 221-222 m
    h, src = p.agl(_tag(alt_msl_m=330.0))
    assert src == "estimated ground" and h == pytest.approx(330.0 - 221.0)
    # a tag with both altitudes fixes the ground; the relative altitude itself always wins
    assert p.agl(_tag(alt_msl_m=300.0, alt_rel_m=50.0)) == (50.0, "relative altitude")
    assert p.agl(_tag(alt_msl_m=310.0)) == (60.0, "ground altitude")
    # home altitude given by the daemon
    q = Prior(PriorParams(ground_msl_m=200.0))
    assert q.agl(_tag(alt_msl_m=275.0)) == (75.0, "ground altitude")


def test_heading_from_the_track_with_the_180_ambiguity_then_the_learned_offset() -> None:
    p = Prior()
    hyps, track = p.headings(_tag(), (0.0, 0.0), 0.0)
    assert track is None and [h.source for h in hyps] == ["none (north assumed)"]
    p.observe_frame(_tag(), (0.0, 0.0), image_yaw_deg=None, track_deg=None)
    hyps, track = p.headings(_tag(), (10.0, 10.0), 0.0)  # flying north-east
    assert track == pytest.approx(45.0)
    assert [round(h.yaw_deg) for h in hyps] == [45, 225]
    # the camera is mounted 90 deg off the direction of motion: learned from registered frames
    e = 10.0
    for _ in range(4):
        e += 10.0
        p.observe_frame(_tag(), (e, e), image_yaw_deg=135.0, track_deg=45.0)
    assert p.mount_offset_deg() == pytest.approx(90.0)
    hyps, _ = p.headings(_tag(), (e + 10.0, e + 10.0), 0.0)
    # the previous image yaw and the track + offset agree (one hypothesis), then the line flown the other way
    assert [(round(h.yaw_deg), h.source) for h in hyps] == [(135, "previous frame"),
                                                           (315, "GPS track + learned offset + 180")]
    # EXIF GPSImgDirection (where the camera points) comes first when present
    hyps, _ = p.headings(_tag(img_direction_deg=10.0), (e + 20.0, e + 20.0), 0.0)
    assert hyps[0].source == "GPSImgDirection" and hyps[0].yaw_deg == pytest.approx(10.0)


def test_circular_median_across_north() -> None:
    m, spread = circular_median_deg([355.0, 2.0, 8.0, 350.0, 5.0])
    assert (m + 180.0) % 360.0 - 180.0 == pytest.approx(2.0) and spread < 7.0


def test_gps_track_and_image_direction_are_read_from_exif() -> None:
    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    data = cv2.imencode(".jpg", img)[1].tobytes()
    ex = piexif.load(synth.exif_bytes(46.84, -91.99, 300.0))
    ex["GPS"][piexif.GPSIFD.GPSTrackRef] = b"T"
    ex["GPS"][piexif.GPSIFD.GPSTrack] = (12345, 100)
    ex["GPS"][piexif.GPSIFD.GPSImgDirectionRef] = b"T"
    ex["GPS"][piexif.GPSIFD.GPSImgDirection] = (2701, 10)
    out = io.BytesIO()
    piexif.insert(piexif.dump(ex), data, out)
    tag = parse_geotag(out.getvalue())
    assert tag.track_deg == pytest.approx(123.45) and tag.img_direction_deg == pytest.approx(270.1)
    assert tag.camera_attitude_deg is None and tag.alt_rel_m is None


def test_the_bank_of_a_coordinated_turn_comes_from_the_gps_track() -> None:
    """Fixes every 1.25 s round a 25.4 m circle at 12 m/s: a coordinated turn banks atan(v^2 / (g r)) =
    30 deg, positive turning right (clockwise seen from above); on a straight line, no bank."""
    import math

    v, r, dt = 12.0, 25.4, 1.25
    for sign in (1.0, -1.0):  # clockwise (a right turn), then anticlockwise
        p = Prior()
        banks = []
        for k in range(6):
            a = sign * v * k * dt / r  # the angle round the centre, from north
            en = (r * math.sin(a), r * math.cos(a))
            banks.append(p.bank_deg(_tag(time_s=100.0 + k * dt), en))
            p.observe_frame(_tag(time_s=100.0 + k * dt), en, image_yaw_deg=None, track_deg=None)
        assert banks[0] is None and banks[1] is None  # two timed steps are needed
        expected = math.degrees(math.atan(v * v / (9.80665 * r)))
        for bank, ahead in banks[2:]:  # the chord of an arc is a little shorter than the arc
            assert sign * bank == pytest.approx(expected, abs=1.5) and sign * ahead == pytest.approx(
                math.degrees(v * dt / r) / 2, abs=0.5)
    p = Prior()
    for k in range(4):
        p.observe_frame(_tag(time_s=100.0 + k * dt), (v * k * dt, 0.0), image_yaw_deg=None, track_deg=None)
    assert p.bank_deg(_tag(time_s=100.0 + 4 * dt), (v * 4 * dt, 0.0)) is None
