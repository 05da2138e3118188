"""The mosaic on engineer C's simulated world and camera (``sitl.world`` + ``sitl.camera.sequence``)
against truth."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from gcs.geo.crs import LocalFrame
from gcs.imagery.ingest import image_files, run_batch
from gcs.imagery.nadir import apply_h
from gcs.imagery.pipeline import MosaicPipeline
from tests.imagery import metrics

world_mod = pytest.importorskip("sitl.world.world")
render_mod = pytest.importorskip("sitl.camera.sequence")


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> tuple[pathlib.Path, dict, MosaicPipeline]:
    wd = tmp_path_factory.mktemp("world")
    meta = world_mod.generate_world(wd, seed=3, size_m=(300.0, 200.0), gsd_m=0.1, blockages=1)
    frame, h = LocalFrame(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float)

    def latlon(x_m: float, y_m: float) -> tuple[float, float]:
        e, n, _ = h @ [x_m / meta["gsd_m"], y_m / meta["gsd_m"], 1.0]
        lon, lat = frame.to_lonlat(e, n)
        return float(lat), float(lon)

    route = [latlon(50, 60), latlon(250, 60), latlon(250, 100), latlon(50, 100)]
    seq = tmp_path_factory.mktemp("seq")
    render_mod.render_sequence(wd, route, seq, spacing_m=12.0, altitude_m=60.0, seed=1, gps_noise_m=2.0)
    pipe = MosaicPipeline()
    run_batch(pipe, image_files(seq / "images"))
    return seq, meta, pipe


@pytest.mark.slow
def test_sitl_sequence_registers_with_subpixel_drift(flown) -> None:
    seq, meta, pipe = flown
    assert len(pipe.placed) >= 30 and not pipe.rejected
    assert all(p.result.status == "registered" for p in pipe.placed[1:])
    truth = [json.loads((seq / "truth" / f"{p.file[:-4]}.json").read_text()) for p in pipe.placed]
    err = metrics.frame_errors_px([p.result.H_raw_to_global for p in pipe.placed],
                                  [np.asarray(t["H_ortho_to_image"]) for t in truth], (640, 480),
                                  ortho_px_per_global_px=pipe.mosaicker.res_m_px / meta["gsd_m"])
    assert err.max() < 1.5, err.round(2)


def test_sitl_georef_error_below_2m_with_2m_gps_noise(flown) -> None:
    seq, meta, pipe = flown
    fit = pipe.fit_georef()
    assert fit.georef.epsg == meta["epsg"]
    c = apply_h(pipe.global_to_mosaic(), [p.result.centre_global_px for p in pipe.placed])
    est = np.column_stack(fit.georef.pixel_to_crs(c[:, 0], c[:, 1]))
    truth = [json.loads((seq / "truth" / f"{p.file[:-4]}.json").read_text()) for p in pipe.placed]
    true_en = np.array([[t["easting_m"], t["northing_m"]] for t in truth])
    assert np.sqrt(np.mean(np.sum((est - true_en) ** 2, 1))) < 2.0
    # the mosaic grid's pixel is the camera's ground pixel, north-up
    assert fit.georef.gsd_m == pytest.approx(60.0 / truth[0]["K"][0][0], rel=0.02)


class _RecordingRoadMapper:
    """Keeps what the pipeline hands a road mapper (the seam between imagery and roads)."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.pipe: MosaicPipeline | None = None

    def add_frame(self, image_bgr, H_img_to_global, seeds_px=()) -> None:
        res = self.pipe.placed[-1].result  # the frame being added, as placed at this moment
        self.calls.append((np.array(image_bgr), np.asarray(H_img_to_global, float), res.H_raw_to_global, res.H_nadir))


def test_road_evidence_gets_the_files_own_pixels_not_a_nadir_warp(flown) -> None:
    """A nadir warp into the frame's size fills the cropped corners with black, and road evidence
    there read as obstructions (a sunlit road came out blocked): the road mapper gets the decoded
    file and the homography of the file's own pixels, tilt included."""
    import cv2

    seq, _, _ = flown
    files = image_files(seq / "images")[:6]
    rec = _RecordingRoadMapper()
    pipe = MosaicPipeline(road_mapper=rec)
    rec.pipe = pipe
    run_batch(pipe, files)
    assert len(rec.calls) == len(pipe.placed) == len(files)
    tilted = 0
    for (img, h, h_raw, h_nadir), path in zip(rec.calls, files):
        decoded = cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == decoded.shape and np.array_equal(img, decoded), path.name
        np.testing.assert_allclose(h, h_raw, rtol=1e-9, atol=1e-9)
        tilted += not np.allclose(h_nadir, np.eye(3), atol=1e-6)
    assert tilted >= 3  # the sequence has attitude noise: a warp would have cropped these frames
