"""Issue 13 item 3: a frame is never rejected for our own bug; each defect found has a test here."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.imagery import adjuster as adjuster_mod
from gcs.imagery.exif import parse_geotag
from gcs.imagery.pipeline import MosaicPipeline, Placed, Rejected
from gcs.imagery.register import Registrar
from tests.imagery import metrics, synth


def _errors(pipe: MosaicPipeline, shots, ortho) -> np.ndarray:
    return metrics.frame_errors_px([p.result.H_raw_to_global for p in pipe.placed], [s.H_ortho_to_image for s in shots],
                                   (640, 480), ortho_px_per_global_px=pipe.mosaicker.res_m_px / ortho.gsd_m)


def test_a_wrong_height_tag_is_registered_not_rejected_with_an_unpack_error(sequence, ortho) -> None:
    """``image: too many values to unpack (expected 4)``: a registration the sanity check rejected carried a
    5-tuple of ``args`` that the caller unpacked into 4 names, and the ValueError was taken for bad input.
    A real JPEG whose RelativeAltitude says 120 m where the camera flew at 60 m took exactly that path."""
    shots = sequence[:8]
    datas = [s.path.read_bytes() for s in shots]
    datas[5] = synth.with_xmp(datas[5], alt_rel=120.0)
    assert parse_geotag(datas[5]).alt_rel_m == pytest.approx(120.0)
    pipe = MosaicPipeline()
    outs = [pipe.process(s.path.name, d) for s, d in zip(shots, datas)]
    pipe.adjust()
    assert all(isinstance(o, Placed) for o in outs) and not pipe.rejected
    r = pipe.placed[5].result
    assert r.status == "registered" and r.method == "ungated"  # the scale-tolerant fallback found it
    assert _errors(pipe, shots, ortho)[5] < 3.0


def test_an_exception_inside_matching_places_the_frame_from_gps_and_names_the_defect(sequence, monkeypatch) -> None:
    shots = sequence[:4]
    pipe = MosaicPipeline()
    for s in shots[:2]:
        pipe.process(s.path.name, s.path.read_bytes())

    def broken(self, pred, q):  # a defect in the registration code, as a KeyError would be
        raise KeyError("bug")

    monkeypatch.setattr(Registrar, "guided", broken)
    monkeypatch.setattr(Registrar, "ungated", broken)
    out = pipe.process(shots[2].path.name, shots[2].path.read_bytes())
    assert isinstance(out, Placed) and not pipe.rejected
    assert out.result.status == "geotag" and "internal error" in out.result.error and "KeyError" in out.result.error
    monkeypatch.undo()
    assert pipe.process(shots[3].path.name, shots[3].path.read_bytes()).result.status == "registered"


def test_a_failing_adjustment_keeps_the_frames_and_their_transforms(sequence, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise FloatingPointError("solver blew up")

    monkeypatch.setattr(adjuster_mod, "solve", broken)
    pipe = MosaicPipeline()
    outs = [pipe.process(s.path.name, s.path.read_bytes()) for s in sequence[:6]]
    pipe.adjust()
    assert all(isinstance(o, Placed) for o in outs) and not pipe.rejected
    assert [p.result.status for p in pipe.placed[1:]] == ["registered"] * 5
    assert not any(p.result.adjusted for p in pipe.placed)


def test_bad_input_is_still_rejected_with_the_field(sequence) -> None:
    pipe = MosaicPipeline()
    data = sequence[0].path.read_bytes()
    out = pipe.process("cut.jpg", data[: len(data) // 2])
    assert isinstance(out, Rejected) and out.field == "jpeg"
    out = pipe.process("junk.jpg", b"\xff\xd8" + bytes(200) + b"\xff\xd9")
    assert isinstance(out, Rejected) and out.field in ("EXIF", "jpeg", "GPSLatitude/GPSLongitude")
