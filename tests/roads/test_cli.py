"""``gcs roads`` in-process through the real CLI parser."""

from __future__ import annotations

import json

import cv2
import numpy as np

from gcs.cli import main
from gcs.roads.metrics import score_masks, seed_from_mask
from tests.roads.synth import road_scene


def test_cli_writes_mask_and_overlay(tmp_path, capsys) -> None:
    img, truth = road_scene(seed=21)
    src = tmp_path / "frame.png"
    cv2.imwrite(str(src), img)
    x, y = seed_from_mask(truth)
    out, ov = tmp_path / "mask.png", tmp_path / "ov.png"
    rc = main(["roads", str(src), "--seed", f"{x},{y}", "--out", str(out), "--mode", "kmeans", "--k", "4",
               "--overlay", str(ov), "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok" and summary["mode"] == "kmeans"
    mask = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert set(np.unique(mask)) <= {0, 255}
    assert score_masks(mask > 0, truth).iou > 0.75  # thesis chain: dilate x3 widens the roads
    assert cv2.imread(str(ov)).shape == img.shape


def test_cli_no_road_at_seed_and_bad_input(tmp_path, capsys) -> None:
    src = tmp_path / "grey.png"
    cv2.imwrite(str(src), np.full((30, 40, 3), 128, np.uint8))
    rc = main(["roads", str(src), "--seed", "500,500", "--out", str(tmp_path / "m.png"), "--mode", "thesis"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "no_seed" in err[0]
    rc = main(["roads", str(tmp_path / "missing.png"), "--seed", "1,1", "--out", str(tmp_path / "m.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot read image" in err[0]
