"""``gcs mosaic`` end to end on a folder with good and bad files."""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import piexif
import pytest

from gcs.cli import main
from gcs.geo.georef import GeoReference
from tests.imagery import synth

REPO = pathlib.Path(__file__).resolve().parents[2]


def _bad_files(folder: pathlib.Path, good: bytes) -> dict[str, str]:
    """Write one file per bad-input case; return name -> expected rejected field."""
    ex = piexif.load(good)
    ex["GPS"] = {}
    ex.pop("thumbnail", None)
    no_gps = synth._with_exif(synth.strip_xmp(good), piexif.dump(ex))
    hdr = bytearray(good)
    i = hdr.find(b"\xff\xdb")
    hdr[i : i + 400] = bytes(400)
    cases = {
        "IMG_00100.jpg": (no_gps, "GPSLatitude/GPSLongitude"),
        "IMG_00101.jpg": (good[: len(good) // 2], "jpeg"),
        "IMG_00102.jpg": (bytes(hdr), "EXIF"),  # the segment chain is broken before the image data
        "IMG_00103.jpg": (synth._with_exif(synth.strip_xmp(good), synth.exif_bytes(46.84, -91.99, 26000.0)),
                          "GPSAltitude"),
        "IMG_00104.jpg": (b"this is not an image\n", "jpeg"),
    }
    for name, (data, _) in cases.items():
        (folder / name).write_bytes(data)
    return {k: v[1] for k, v in cases.items()}


@pytest.fixture(scope="module")
def run_dir(sequence, tmp_path_factory) -> tuple[pathlib.Path, dict[str, str], int]:
    src = tmp_path_factory.mktemp("imgs")
    for s in sequence[:8]:
        shutil.copy(s.path, src / s.path.name)
    (src / sequence[8].path.name).write_bytes(synth.strip_xmp(sequence[8].path.read_bytes()))
    expected = _bad_files(src, sequence[0].path.read_bytes())
    out = tmp_path_factory.mktemp("out")
    lon, lat = synth.ORIGIN_LONLAT
    code = main(["mosaic", str(src), "--out", str(out), "--window", "1000x800", "--json",
                 f"--seed-lonlat={lon + 0.001},{lat - 0.0005}"])
    return out, expected, code


@pytest.mark.slow
def test_cli_writes_every_output_and_keeps_bad_files_aside(run_dir, capsys) -> None:
    out, expected, code = run_dir
    assert code == 0
    doc = json.loads((out / "frames.json").read_text())
    frames = {f["file"]: f for f in doc["frames"]}
    assert len(frames) == 9 and all(f["status"] == "registered" for f in list(frames.values())[1:])
    assert {r["file"]: r["field"] for r in doc["rejected"]} == expected
    for name in expected:  # kept aside with the reason, the source folder untouched
        assert (out / "rejected" / name).exists()
        assert name in (out / "rejected" / f"{name}.reason.txt").read_text()
    f = frames["IMG_00003.jpg"]
    assert np.asarray(f["H_image_to_mosaic"]).shape == (3, 3) and f["inliers"] > 50
    assert abs(f["est_lat_deg"] - f["exif_lat_deg"]) < 1e-4 and f["gps_residual_m"] < 8.0
    assert not frames["IMG_00009.jpg"]["attitude_from_exif"]
    # the global adjustment's per-frame residuals
    assert all(f["adjusted"] and f["links"] >= 1 and f["link_rms_px"] < 3.0 for f in frames.values())
    assert all(f["adjusted_gps_residual_m"] < 8.0 and len(f["tilt_deg"]) == 2 for f in frames.values())
    assert frames["IMG_00003.jpg"]["match_method"] == "guided" and frames["IMG_00003.jpg"]["agl_source"] == "relative altitude"
    s = doc["summary"]
    assert s["registered_fraction"] == 1.0 and s["skipped_redundant"] == 0 and doc["skipped"] == []
    assert s["adjustment"]["links"] >= 8 and 0.5 < s["adjustment"]["sigma_gps_m"] < 5.0
    g = GeoReference.loads((out / "georef.json").read_text())
    assert g.epsg == 32615 and 0.5 < g.residual_rms_m < 5.0 and g.n_points >= 8


def test_cli_geotiff_matches_georef_json(run_dir) -> None:
    import cv2
    import rasterio

    out, _, _ = run_dir
    g = GeoReference.loads((out / "georef.json").read_text())
    png = cv2.imread(str(out / "mosaic.png"))
    with rasterio.open(out / "mosaic.tif") as ds:
        assert ds.crs.to_epsg() == 32615 and (ds.width, ds.height) == (png.shape[1], png.shape[0])
        e, n = ds.transform @ (100.5, 200.5)  # pixel centre (100, 200)
        rgb = np.dstack([ds.read(b) for b in (1, 2, 3)])
    assert (e, n) == pytest.approx(tuple(float(v) for v in g.pixel_to_crs(100, 200)), abs=1e-6)
    assert np.array_equal(rgb[..., ::-1], png)


def test_cli_writes_road_outputs_when_the_road_mapper_exists(run_dir) -> None:
    roadmap = pytest.importorskip("gcs.roads.roadmap")
    try:
        roadmap.RoadMapper(rng=0)
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"gcs.roads RoadMapper does not load: {exc}")
    out, _, _ = run_dir
    for name in ("roads.png", "roads.tif", "roads.geojson", "roads_overlay.png"):
        assert (out / name).exists(), name


def test_cli_bad_folder_is_one_line_and_exit_2(tmp_path) -> None:
    p = subprocess.run([sys.executable, "-m", "gcs", "mosaic", str(tmp_path / "nope"), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=REPO, timeout=60, check=False)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0 and "not a folder" in p.stderr


def test_cli_exits_1_when_nothing_can_be_placed(tmp_path, capsys) -> None:
    src = tmp_path / "imgs"
    src.mkdir()
    (src / "IMG_00001.jpg").write_bytes(b"\xff\xd8 broken")
    assert main(["mosaic", str(src), "--out", str(tmp_path / "o"), "--no-roads"]) == 1
    assert "no frame could be placed" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_frames_json_accounts_for_every_image_of_the_folder(run_dir, sequence) -> None:
    out, expected, _ = run_dir
    doc = json.loads((out / "frames.json").read_text())
    good = [s.path.name for s in sequence[:9]]
    entries = {e["file"]: e for e in doc["images"]}
    assert len(doc["images"]) == len(entries) == 14 == doc["summary"]["images"]
    assert set(entries) == set(good) | set(expected)
    assert [e["file"] for e in doc["images"]] == good + sorted(expected)  # capture order
    assert all(entries[n]["status"] == "registered" for n in good[1:])
    for name, field in expected.items():
        assert entries[name]["status"] == "rejected" and entries[name]["reason"].startswith(field + ": ")
    assert all(r["status"] == "rejected" for r in doc["rejected"])
