"""The real DJI Phantom 3 frames: all placed, registered, GPS residual reported."""

from __future__ import annotations

import numpy as np

from gcs.imagery.features import FeatureParams
from gcs.imagery.ingest import image_files, run_batch
from gcs.imagery.mosaic import MosaicParams
from gcs.imagery.pipeline import MosaicPipeline, PipelineParams
import pytest


@pytest.mark.slow
def test_all_18_brighton_frames_are_placed_and_georeferenced(brighton_dir) -> None:
    params = PipelineParams(mosaic=MosaicParams(features=FeatureParams(n_features=3000)), max_side_px=800)
    pipe = MosaicPipeline(params)
    run_batch(pipe, image_files(brighton_dir))
    assert not pipe.rejected and len(pipe.placed) == 18
    registered = [p.file for p in pipe.placed if p.result.status == "registered"]
    assert len(registered) >= 16, [(p.file, p.result.error) for p in pipe.placed]
    # the return line's yaw tags say -135 deg, but its images are oriented like the other lines':
    # those frames are registered with the image's own yaw, and say so
    line2 = [p.result for p in pipe.placed if p.file in {f"DJI_00{i}.JPG" for i in range(24, 30)}]
    assert all(r.yaw_source != "exif" for r in line2 if r.status == "registered")
    fit = pipe.fit_georef()
    assert fit.georef.epsg == 32615 and fit.georef.residual_rms_m < 4.0
    assert abs(fit.georef.gsd_m - 40.0 / (3.61 / 6.17 * 800)) < 0.01  # 40 m AGL, 800 px wide
    recs = pipe.frame_records(fit.georef)
    res = np.array([r["gps_residual_m"] for r in recs])
    assert res.max() < 8.0 and all(abs(r["est_lat_deg"] - 46.8427) < 0.001 for r in recs)
