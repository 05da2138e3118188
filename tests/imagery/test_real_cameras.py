"""Flights that carry no attitude and no height above take-off (EXIF GPS with AMSL altitude only).

The real Canon SX260 survey (``aerial_caliterra``), the real DJI frames with their XMP stripped, and a
sitl flight with its XMP stripped (truth known): every frame registered by features, none rejected,
the heights and headings found without a prior.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from gcs.geo.crs import LocalFrame
from gcs.imagery.exif import parse_geotag
from gcs.imagery.gps_lag import track_at
from gcs.imagery.ingest import image_files, run_batch
from gcs.imagery.nadir import apply_h
from gcs.imagery.pipeline import MosaicPipeline
from tests.conftest import shared_path
from tests.imagery import metrics, synth


def _run(files: list[pathlib.Path], datas: list[bytes] | None = None) -> MosaicPipeline:
    pipe = MosaicPipeline()
    if datas is None:
        run_batch(pipe, files)
    else:
        for f, d in zip(files, datas):
            pipe.process(f.name, d)
    pipe.adjust()
    return pipe


@pytest.fixture(scope="module")
def caliterra() -> MosaicPipeline:
    return _run(image_files(shared_path("aerial_caliterra", "images")))


@pytest.mark.slow
def test_caliterra_canon_frames_all_register_by_features(caliterra) -> None:
    pipe = caliterra
    assert not pipe.rejected and len(pipe.placed) == 75
    reg = [p for p in pipe.placed if p.result.status == "registered"]
    assert len(reg) >= 0.95 * 75, [(p.file, p.result.error) for p in pipe.placed if p.result.status != "registered"]
    assert all(p.result.adjusted and p.result.links >= 1 for p in reg)
    # the metadata prediction alone fails on many of them (the images turn between shots): the ungated match
    assert sum(p.result.method == "ungated" for p in reg) >= 10
    # one consistent map: every frame agrees with its linked frames to a few pixels
    rms = np.array([p.result.pair_rms_px for p in reg])
    assert np.median(rms) < 3.0 and rms.max() < 6.0


def test_caliterra_heights_come_from_the_images_not_the_drifting_gps_altitude(caliterra) -> None:
    pipe = caliterra
    tags = [p.tag for p in pipe.placed]
    assert all(t.alt_rel_m is None and t.camera_attitude_deg is None for t in tags)
    # the camera's GPS altitude climbs by about 110 m over the flight, its image scale does not
    assert tags[-1].alt_msl_m - tags[0].alt_msl_m > 90.0
    m = pipe.mosaicker
    agl = np.array([np.exp(f.params[2]) * m.res_m_px * np.sqrt(f.camera.fx_px * f.camera.fy_px) for f in m.frames])
    assert np.percentile(agl[10:], 90) / np.percentile(agl[10:], 10) < 1.4
    # the working grid was re-scaled from the assumed 60 m to the measured height
    assert m.rescales >= 1 and 0.03 < m.res_m_px < 0.08
    # the camera's GPS scatters by tens of metres around the image-consistent track (reported, not hidden)
    g = np.array([p.result.gps_residual_m for p in pipe.placed])
    assert np.isfinite(g).all() and np.sqrt(np.mean(g**2)) < 15.0


def _image_track_floor(pipe: MosaicPipeline) -> float:
    """RMS (m) of the best similarity of the adjusted image track, at the fixes' times, onto the fixes."""
    m = pipe.mosaicker
    t = np.array([f.tag.time_s for f in m.frames], float)
    c = np.array([f.result.centre_global_px for f in m.frames]) * m.res_m_px
    img = track_at(t, np.column_stack([c[:, 0], -c[:, 1]]), t - m.gps_lag_s)
    za = img @ [1, 1j] - np.mean(img @ [1, 1j])
    en = np.array([f.en_m for f in m.frames])
    zb = en @ [1, 1j] - np.mean(en @ [1, 1j])
    return float(np.sqrt(np.mean(np.abs(np.vdot(za, zb) / np.vdot(za, za) * za - zb) ** 2)))


def test_caliterra_gps_residual_is_the_cameras_gps_noise_floor(caliterra) -> None:
    """Why Caliterra's GPS residual stays near 14 m (not the 5 m asked for): the Canon's own GPS.

    * It runs about 2 s behind the exposures (found from the images; 16.6 m RMS without that model).
    * What is left is the floor of any map that keeps the images consistent: the adjusted residual equals the
      best similarity of the image track onto the fixes (the adjustment leaves nothing on the table).
    * The GPS contradicts the images: frames whose images overlap (matched, kept by the adjustment) have fixes
      up to 37 m further apart than the images put them, and further apart than a frame is long (IMG_9386 and
      IMG_9393: 75 m, footprint 72 x 54 m).
    """
    pipe = caliterra
    m = pipe.mosaicker
    assert 1.5 < m.gps_lag_s < 3.0
    g = np.array([p.result.gps_residual_m for p in pipe.placed])
    rms = float(np.sqrt(np.mean(g**2)))
    assert rms < 15.0
    assert rms < 1.03 * _image_track_floor(pipe)
    job, last = m.adjuster.build(m), m.adjuster.last
    assert job is not None and last is not None and len(last.kept) == len(job.links)
    beyond, excess = 0, 0.0
    for lk, kept in zip(job.links, last.kept):
        a, b = m.frames[job.index[lk.i]], m.frames[job.index[lk.j]]
        if not kept:
            continue
        side = max(a.size_px) * np.exp(a.params[2]) * m.res_m_px  # the footprint's long side, m
        d_gps = np.hypot(*np.subtract(a.en_m, b.en_m))
        beyond += bool(d_gps > side)
        excess = max(excess, d_gps - np.hypot(*np.subtract(a.params[:2], b.params[:2])) * m.res_m_px)
    assert beyond >= 1 and excess > 30.0


@pytest.fixture(scope="module")
def brighton_bare(brighton_dir) -> tuple[MosaicPipeline, list]:
    files = image_files(brighton_dir)
    datas = [synth.strip_xmp(f.read_bytes()) for f in files]
    return _run(files, datas), [parse_geotag(f.read_bytes()) for f in files]


@pytest.mark.slow
def test_dji_frames_without_xmp_register_and_their_height_is_found(brighton_bare) -> None:
    pipe, tags_xmp = brighton_bare
    assert not pipe.rejected and all(p.tag.alt_rel_m is None and p.tag.camera_attitude_deg is None for p in pipe.placed)
    reg = [p for p in pipe.placed if p.result.status == "registered"]
    assert len(reg) >= 17, [(p.file, p.result.error) for p in pipe.placed]
    m = pipe.mosaicker
    agl = np.median([np.exp(f.params[2]) * m.res_m_px * np.sqrt(f.camera.fx_px * f.camera.fy_px)
                     for f in m.frames if f.params is not None])
    true_agl = np.median([t.alt_rel_m for t in tags_xmp])  # the stripped RelativeAltitude (about 40 m)
    assert agl == pytest.approx(true_agl, rel=0.2)  # trees 20 m tall raise the apparent ground
    g = np.array([p.result.gps_residual_m for p in reg])
    assert np.sqrt(np.mean(g**2)) < 3.0


@pytest.fixture(scope="module")
def sitl_seq(tmp_path_factory) -> tuple[pathlib.Path, dict]:
    world = pytest.importorskip("sitl.world.world")
    render = pytest.importorskip("sitl.camera.sequence")
    wd = tmp_path_factory.mktemp("world")
    meta = world.generate_world(wd, seed=4, size_m=(300.0, 220.0), gsd_m=0.1, blockages=1)
    frame, h = LocalFrame(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float)

    def latlon(x_m: float, y_m: float) -> tuple[float, float]:
        e, n, _ = h @ [x_m / meta["gsd_m"], y_m / meta["gsd_m"], 1.0]
        lon, lat = frame.to_lonlat(e, n)
        return float(lat), float(lon)

    route = [latlon(50, 60), latlon(250, 60), latlon(250, 110), latlon(50, 110), latlon(50, 160), latlon(250, 160)]
    seq = tmp_path_factory.mktemp("seq")
    render.render_sequence(wd, route, seq, spacing_m=15.0, altitude_m=60.0, seed=2, gps_noise_m=2.0)
    return seq, meta


@pytest.fixture(scope="module")
def sitl_bare(sitl_seq) -> tuple[pathlib.Path, dict, MosaicPipeline]:
    seq, meta = sitl_seq
    files = image_files(seq / "images")
    return seq, meta, _run(files, [synth.strip_xmp(f.read_bytes()) for f in files])


@pytest.mark.slow
def test_sitl_flight_without_attitude_or_height_matches_the_truth(sitl_bare) -> None:
    seq, meta, pipe = sitl_bare
    assert not pipe.rejected and all(p.tag.camera_attitude_deg is None for p in pipe.placed)
    assert all(p.result.status == "registered" for p in pipe.placed)
    truth = [json.loads((seq / "truth" / f"{p.file[:-4]}.json").read_text()) for p in pipe.placed]
    err = metrics.frame_errors_px([p.result.H_raw_to_global for p in pipe.placed],
                                  [np.asarray(t["H_ortho_to_image"]) for t in truth], (640, 480),
                                  ortho_px_per_global_px=pipe.mosaicker.res_m_px / meta["gsd_m"])
    # without an attitude tag a frame's tilt trades against its GPS position (1 deg = 1 m at 60 m): the frame at the
    # end of the flight, held by GPS and by its predecessors only, is the worst
    assert np.median(err) < 1.5 and err.max() < 6.0, err.round(2)
    # the height (60 m) from GPS baselines against image displacements
    assert pipe.mosaicker.res_m_px == pytest.approx(60.0 / truth[0]["K"][0][0], rel=0.05)
    # the georeference against the true camera positions, through the adjusted nadir points
    fit = pipe.fit_georef()
    c = apply_h(pipe.global_to_mosaic(), [p.result.centre_global_px for p in pipe.placed])
    est = np.column_stack(fit.georef.pixel_to_crs(c[:, 0], c[:, 1]))
    true_en = np.array([[t["easting_m"], t["northing_m"]] for t in truth])
    assert np.sqrt(np.mean(np.sum((est - true_en) ** 2, 1))) < 2.0
    # the tilts (the render's 2 deg attitude noise) are estimated, not assumed nadir
    tilt = np.array([p.result.tilt_deg for p in pipe.placed])
    true_rp = np.array([[t["roll_deg"], t["pitch_deg"]] for t in truth])
    assert np.sqrt(np.mean((tilt - true_rp) ** 2)) < 0.7


@pytest.mark.slow
def test_a_camera_gps_two_seconds_behind_its_exposures_is_found_and_the_georeference_keeps(sitl_seq) -> None:
    """The same sitl flight, XMP stripped, its EXIF fixes moved to where the camera was 2 s earlier (10 m back
    along track at 5 m/s, the sign flipping from line to line), 2 m GPS noise kept."""
    seq, meta = sitl_seq
    files = image_files(seq / "images")
    truth = [json.loads((seq / "truth" / f"{f.stem}.json").read_text()) for f in files]
    pipe = _run(files, [synth.strip_xmp(d) for d in synth.lag_gps([f.read_bytes() for f in files], truth, 2.0)])
    m = pipe.mosaicker
    assert m.gps_lag_s == pytest.approx(2.0, abs=0.3)
    assert all(p.result.status == "registered" for p in pipe.placed)
    # each fix against the image track 2 s before its frame: the GPS noise (2 m per axis: 2.8 m RMS)
    g = np.array([p.result.gps_residual_m for p in pipe.placed])
    assert np.sqrt(np.mean(g**2)) < 3.5
    # the fixes as tagged are 10 m off the adjusted nadir points
    c = np.array([p.result.centre_global_px for p in pipe.placed]) * m.res_m_px
    nadir = np.column_stack([m.origin_en_m[0] + c[:, 0], m.origin_en_m[1] - c[:, 1]])
    assert np.sqrt(np.mean(np.sum((nadir - np.array([f.en_m for f in m.frames])) ** 2, 1))) > 7.0
    # the georeference at the true camera positions: the fixes are taken at the exposures
    fit = pipe.fit_georef()
    px = apply_h(pipe.global_to_mosaic(), [p.result.centre_global_px for p in pipe.placed])
    est = np.column_stack(fit.georef.pixel_to_crs(px[:, 0], px[:, 1]))
    true_en = np.array([[t["easting_m"], t["northing_m"]] for t in truth])
    assert np.sqrt(np.mean(np.sum((est - true_en) ** 2, 1))) < 1.0
    err = metrics.frame_errors_px([p.result.H_raw_to_global for p in pipe.placed],
                                  [np.asarray(t["H_ortho_to_image"]) for t in truth], (640, 480),
                                  ortho_px_per_global_px=m.res_m_px / meta["gsd_m"])
    # the last frame, held by its GPS and two predecessors, is the worst (5.9 px, 0.7 m; 3.8 px without the lag)
    assert np.median(err) < 1.5 and err.max() < 7.0, err.round(2)
