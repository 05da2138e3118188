"""Road networks from the shared OSM extracts, the simulator's prior roads, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gcs.survey.corridor import CorridorParams, build_corridor
from gcs.survey.roadnet import RoadNetworkError, RoadParams, load_road_network, parse_geojson_roads
from tests.conftest import shared_path

# bounds from shared/data/osm/SOURCE.md: (lon_min, lon_max, lat_min, lat_max), highway way count
OSM = {
    "West-Oakland.osm.bz2": ((-122.30258, -122.29825, 37.80615, 37.80914), 31),
    "planet_10.068_48.135_10.071_48.137.osm": ((10.068, 10.071, 48.135, 48.137), 19),
    "pyrosm_test.osm.pbf": ((26.93, 26.97, 60.52, 60.54), 343),
}


@pytest.mark.parametrize("name", sorted(OSM))
def test_osm_extracts_load_inside_their_bounds(name):
    (lon0, lon1, lat0, lat1), n_highway = OSM[name]
    path = shared_path("osm", name)
    net = load_road_network(path)
    assert net.n_edges > 10 and net.total_length_m > 300
    ll = net.to_lonlat(net.xy_m)
    slack = 0.01  # extracts keep whole ways, which run past the bbox (~1 km at most here)
    assert lon0 - slack <= ll[:, 0].min() and ll[:, 0].max() <= lon1 + slack
    assert lat0 - slack <= ll[:, 1].min() and ll[:, 1].max() <= lat1 + slack
    everything = load_road_network(path, params=RoadParams(highways=None))
    assert len(set(everything.road_id)) <= n_highway
    assert everything.n_edges >= net.n_edges
    assert 32601 <= net.epsg <= 32660  # northern UTM


def test_highway_filter_drops_footways():
    path = shared_path("osm", "West-Oakland.osm.bz2")
    drivable = load_road_network(path)
    walk = load_road_network(path, params=RoadParams(highways=frozenset({"footway"})))
    assert set(walk.road_id).isdisjoint(drivable.road_id)
    # the extract has 7 footway ways (osmium count of highway=footway)
    assert len(set(walk.road_id)) == 7


def test_sitl_world_prior_roads_load_and_connect_start_to_goal(world_roads):
    path, meta = world_roads
    net = load_road_network(path)
    feats = json.loads(path.read_text())["features"]
    assert len(set(net.road_id)) == len(feats)
    s = net.to_xy(meta["rover_start"]["lon_deg"], meta["rover_start"]["lat_deg"])
    g = net.to_xy(meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    cor = build_corridor(net, s, g)
    assert cor.connected
    # the world's own prior-graph route length (world.json rover_route.graph_prior_m) within 5 %
    assert cor.path_length_m == pytest.approx(meta["rover_route"]["graph_prior_m"], rel=0.05)


def _fc(*coords_list, props=None):
    return json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": dict(props or {}), "geometry": {"type": "LineString", "coordinates": c}}
        for c in coords_list]})


def test_geojson_crossing_lines_are_noded():
    net = parse_geojson_roads(_fc([[10.0, 48.0], [10.002, 48.0]], [[10.001, 47.999], [10.001, 48.001]]))
    assert (net.n_nodes, net.n_edges) == (5, 4)
    degree = np.bincount(net.edges.ravel(), minlength=net.n_nodes)
    assert sorted(degree.tolist()) == [1, 1, 1, 1, 4]


@pytest.mark.parametrize("text, match", [
    ('{"type": "FeatureCollection", "features": []}', "no LineString"),
    ("{not json", "invalid JSON"),
    ('{"type": "Topology"}', "unsupported GeoJSON type"),
    (_fc([[10.0, 48.0], [10.001, 48.0]], [[10.0, 48.0]]), r"features\[1\]\.geometry\.coordinates"),
    (_fc([[10.0, 48.0], ["a", 48.0]]), r"features\[0\]\.geometry\.coordinates"),
    (_fc([[48.0, 100.0], [48.0, 100.001]]), r"\[lon, lat\]"),
    (_fc([[10.0, 48.0], [10.001, 48.0]], props={"highway": "footway"}), "no LineString"),
])
def test_bad_geojson_names_what_is_wrong(text, match):
    with pytest.raises(RoadNetworkError, match=match):
        parse_geojson_roads(text, source="roads.geojson")


def test_file_errors(tmp_path):
    with pytest.raises(RoadNetworkError, match="file not found"):
        load_road_network(tmp_path / "missing.osm")
    (tmp_path / "roads.shp").write_bytes(b"x")
    with pytest.raises(RoadNetworkError, match="unknown road file type"):
        load_road_network(tmp_path / "roads.shp")
    (tmp_path / "bad.osm").write_text("<osm version='0.6'><node id='1' lat='1' lon='1'/></osm>")
    with pytest.raises(RoadNetworkError, match="empty road network"):
        load_road_network(tmp_path / "bad.osm")


def test_start_far_from_any_road_is_an_error():
    net = parse_geojson_roads(_fc([[10.0, 48.0], [10.01, 48.0]]))
    far = net.to_xy(10.005, 48.01)  # ~1.1 km north
    with pytest.raises(RoadNetworkError, match=r"start is \d+ m from the nearest road"):
        build_corridor(net, far, net.to_xy(10.01, 48.0))


def test_disconnected_graph_is_an_error():
    net = parse_geojson_roads(_fc([[10.0, 48.0], [10.01, 48.0]], [[10.0, 48.02], [10.01, 48.02]]))
    with pytest.raises(RoadNetworkError, match="disconnected"):
        build_corridor(net, net.to_xy(10.0, 48.0), net.to_xy(10.01, 48.02), params=CorridorParams(max_snap_m=100))


def test_subdivided_cuts_long_edges_into_short_pieces_of_the_same_roads():
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": "long"},
         "geometry": {"type": "LineString", "coordinates": [[10.0, 48.0], [10.004, 48.0], [10.004, 48.0005]]}},
        {"type": "Feature", "properties": {"id": "short"},
         "geometry": {"type": "LineString", "coordinates": [[10.0, 48.0], [10.0, 48.00005]]}}]}
    net = parse_geojson_roads(json.dumps(fc))
    cut = net.subdivided(8.0)
    assert cut.lengths_m.max() <= 8.0 + 1e-6
    assert cut.total_length_m == pytest.approx(net.total_length_m, rel=1e-9)
    assert cut.n_edges > 40 and set(cut.road_id) == set(net.road_id)
    assert len(set(cut.components().tolist())) == len(set(net.components().tolist())) == 1
    # the short edge (5.6 m) stays one edge; the original nodes are kept, in place
    assert cut.road_id.count("short") == 1
    np.testing.assert_array_equal(cut.xy_m[:net.n_nodes], net.xy_m)
    with pytest.raises(ValueError, match="max_len_m"):
        net.subdivided(0.0)
