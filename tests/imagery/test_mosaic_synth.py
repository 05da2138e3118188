"""The incremental mosaic on rendered sequences against truth: placement, drift, georef, failures."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.imagery.mosaic import MosaicParams
from gcs.imagery.nadir import apply_h
from gcs.imagery.pipeline import MosaicPipeline, PipelineParams, Placed
from tests.imagery import metrics, synth


def _run(shots, datas=None, **mosaic_kw) -> MosaicPipeline:
    pipe = MosaicPipeline(PipelineParams(mosaic=MosaicParams(**mosaic_kw)))
    for i, s in enumerate(shots):
        pipe.process(s.path.name, s.path.read_bytes() if datas is None or datas[i] is None else datas[i])
    pipe.adjust()  # the end of the batch: every frame adjusted (as before writing outputs)
    return pipe


def _errors(pipe: MosaicPipeline, shots, ortho, skip=()) -> np.ndarray:
    """Per-frame error (px) against truth, aligned on the frames not in ``skip``."""
    mask = [i not in skip for i in range(len(shots))]
    return metrics.frame_errors_px([p.result.H_raw_to_global for p in pipe.placed], [s.H_ortho_to_image for s in shots],
                                   (640, 480), ortho_px_per_global_px=pipe.mosaicker.res_m_px / ortho.gsd_m,
                                   fit_mask=mask)


@pytest.fixture(scope="module")
def clean(sequence) -> MosaicPipeline:
    return _run(sequence, window_px=(1200, 900))


@pytest.mark.slow
def test_every_frame_registers_with_drift_below_3px(clean, sequence, ortho) -> None:
    assert [p.result.status for p in clean.placed] == ["registered"] * len(sequence)
    assert all(p.result.adjusted and p.result.links >= 1 for p in clean.placed)
    assert min(p.result.inliers for p in clean.placed[1:]) >= 50
    err = _errors(clean, sequence, ortho)
    assert err.max() < 3.0, err.round(2)


def test_georef_within_2m_of_truth_with_2m_gps_noise(clean, sequence) -> None:
    fit = clean.fit_georef()
    g2m = clean.global_to_mosaic()
    c = apply_h(g2m, [p.result.centre_global_px for p in clean.placed])
    est = np.column_stack(fit.georef.pixel_to_crs(c[:, 0], c[:, 1]))
    true_en = np.array([s.true_en_m for s in sequence])
    assert np.sqrt(np.mean(np.sum((est - true_en) ** 2, 1))) < 2.0
    # the residual against the (noisy) geotags is reported and is about the GPS noise
    assert 1.0 < fit.georef.residual_rms_m < 4.5 and fit.georef.epsg == 32615


def test_travelling_window_stays_bounded_and_holds_the_newest_frame(clean) -> None:
    canvas, (ox, oy) = clean.mosaicker.canvas
    assert canvas.shape == (900, 1200, 3) and clean.mosaicker.window.shifts > 0
    x, y = clean.placed[-1].result.centre_global_px
    assert clean.mosaicker.window.filled[int(y - oy), int(x - ox)]
    x0, _, x1, _ = clean.mosaicker.extent_px()
    assert (x1 - x0) > 1200  # the map outgrew the window, which cropped the oldest frames


def test_full_rerender_places_cropped_frames_exactly(clean, sequence, ortho) -> None:
    import cv2

    mosaic = clean.render(lambda name: cv2.imread(str(sequence[0].path.parent / name)))
    g2m = clean.global_to_mosaic()
    # the first frame (long cropped out of the window) is still where its transform says
    p0 = clean.placed[0]
    img0 = cv2.imread(str(sequence[0].path))
    warped = cv2.warpPerspective(img0, g2m @ p0.result.H_raw_to_global, (mosaic.shape[1], mosaic.shape[0]))
    cx, cy = (int(v) for v in apply_h(g2m, [p0.result.centre_global_px])[0])
    a = mosaic[cy - 20 : cy + 20, cx - 20 : cx + 20].astype(float)
    b = warped[cy - 20 : cy + 20, cx - 20 : cx + 20].astype(float)
    assert mosaic.any(axis=2).mean() > 0.5 and np.abs(a - b).mean() < 25.0


def test_blank_frame_is_placed_from_its_geotag_and_the_run_goes_on(sequence, ortho) -> None:
    shots = sequence[:10]
    datas = [None] * len(shots)
    datas[5] = synth.replace_pixels(shots[5].path.read_bytes(), np.full((480, 640, 3), 90, np.uint8))
    pipe = _run(shots, datas)
    r = pipe.placed[5].result
    assert r.status == "geotag" and "features" in r.error
    assert all(p.result.status == "registered" for p in pipe.placed[6:])
    # the geotag placement is honest: about the GPS noise away from the truth, not skewed
    err = _errors(pipe, shots, ortho, skip=(5,))
    assert err[5] < 60.0 and np.delete(err, 5).max() < 3.0


def test_blurred_frame_is_registered_exactly_or_flagged(sequence, ortho) -> None:
    import cv2

    shots = sequence[:8]
    datas = [None] * len(shots)
    img = cv2.imread(str(shots[4].path))
    datas[4] = synth.replace_pixels(shots[4].path.read_bytes(), cv2.GaussianBlur(img, (0, 0), 6.0))
    pipe = _run(shots, datas)
    r = pipe.placed[4].result
    err = _errors(pipe, shots, ortho, skip=(4,))
    assert (r.status == "registered" and err[4] < 3.0) or (r.status == "geotag" and r.error)
    assert all(p.result.status == "registered" for p in pipe.placed[5:]) and np.delete(err, 4).max() < 3.0


@pytest.mark.slow
def test_wrong_geotag_is_never_silently_skewed(sequence, ortho) -> None:
    shots = sequence[:10]
    datas = [None] * len(shots)
    datas[6] = synth.shift_gps(shots[6].path.read_bytes(), ortho, 45.0, -30.0)
    pipe = _run(shots, datas)
    err = _errors(pipe, shots, ortho, skip=(6,))
    r = pipe.placed[6].result
    # either found by the images (then exactly) or placed from the bad geotag and flagged
    assert (r.status == "registered" and err[6] < 3.0) or (r.status == "geotag" and r.error)
    assert all(p.result.status == "registered" for p in pipe.placed[7:])


def test_frame_without_xmp_is_still_registered(sequence, ortho) -> None:
    shots = sequence[:8]
    datas = [None] * len(shots)
    datas[4] = synth.strip_xmp(shots[4].path.read_bytes())
    pipe = _run(shots, datas)
    assert isinstance(pipe.placed[4], Placed) and len(pipe.placed) == 8
    r = pipe.placed[4].result
    assert not r.attitude_known and r.status == "registered"
    assert _errors(pipe, shots, ortho, skip=(4,))[4] < 3.0  # its tilt is absorbed by a homography fit
