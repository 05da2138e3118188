"""``gcs demo``'s ground-truth check: did the rover's track enter a blockage?"""

import json

import pytest

from gcs.commands.demo import blockages_crossed, load_blockages

LON0, LAT0 = 149.16, -35.36
D = 1e-4  # ~9 m in latitude, ~9 m in longitude at this latitude


def _square(cx: float, cy: float, half: float) -> list[list[float]]:
    return [[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half],
            [cx - half, cy - half]]


@pytest.fixture()
def blockages_file(tmp_path):
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": 1, "kind": "debris"},
         "geometry": {"type": "Polygon", "coordinates": [_square(LON0 + 5 * D, LAT0, D)]}},
        {"type": "Feature", "properties": {"id": 2, "kind": "flood"},
         "geometry": {"type": "Point", "coordinates": [LON0, LAT0 + 10 * D]}},
    ]}
    path = tmp_path / "blockages.geojson"
    path.write_text(json.dumps(doc))
    return path


def test_track_through_a_polygon_between_samples_is_caught(blockages_file):
    blocks = load_blockages(blockages_file)
    # two samples either side of the debris square: no sample inside, the segment crosses it
    track = [(LON0, LAT0), (LON0 + 10 * D, LAT0)]
    assert blockages_crossed(track, blocks) == [{"id": 1, "kind": "debris"}]


def test_detour_around_the_polygon_is_clean(blockages_file):
    blocks = load_blockages(blockages_file)
    track = [(LON0, LAT0), (LON0, LAT0 - 3 * D), (LON0 + 10 * D, LAT0 - 3 * D), (LON0 + 10 * D, LAT0)]
    assert blockages_crossed(track, blocks) == []
    assert blockages_crossed([], blocks) == []


def test_point_blockage_gets_a_few_metres_radius(blockages_file):
    blocks = load_blockages(blockages_file)
    near = [(LON0 + 0.2 * D, LAT0 + 10 * D)]   # ~2 m from the point: inside the 3 m buffer
    far = [(LON0 + 0.6 * D, LAT0 + 10 * D)]    # ~5.5 m away
    assert blockages_crossed(near, blocks) == [{"id": 2, "kind": "flood"}]
    assert blockages_crossed(far, blocks) == []


def test_bad_geometry_names_the_file_and_feature(tmp_path):
    path = tmp_path / "blockages.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}}]}))
    with pytest.raises(ValueError, match=r"blockages.geojson: feature 0"):
        load_blockages(path)
