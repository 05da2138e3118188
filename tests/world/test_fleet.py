"""Worlds for a fleet: a start/goal per rover forced around a blockage, a home per copter.

The route property is checked here independently of the generator: a Dijkstra written in
this file over ``prior_roads.geojson`` (lengths from our own pyproj projection), with and
without the roads ``blockages.geojson`` blocks, and shapely against the blockage polygons.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math

import cv2
import numpy as np
import pytest
import shapely
from pyproj import Transformer

from sitl.tools import main
from sitl.world import WorldError, generate_world

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

KW = dict(seed=1, size_m=(700.0, 500.0), gsd_m=0.5)
ROVERS, COPTERS = 3, 4
NEW_KEYS = ("rovers", "copters")


@pytest.fixture(scope="module")
def worlds(tmp_path_factory):
    """The same seed three times: the defaults, a fleet via the CLI, and the fleet again."""
    root = tmp_path_factory.mktemp("fleet")
    generate_world(root / "default", **KW)
    for name in ("fleet", "again"):
        assert main(["world", "--out", str(root / name), "--seed", "1", "--size-m", "700x500", "--gsd-m", "0.5",
                     "--rovers", str(ROVERS), "--copters", str(COPTERS)]) == 0
    return root


def _meta(d):
    return json.loads((d / "world.json").read_text())


def _utm(meta):
    tr = Transformer.from_crs("EPSG:4326", f"EPSG:{meta['epsg']}", always_xy=True)
    return lambda lon, lat: np.stack(tr.transform(np.asarray(lon, float), np.asarray(lat, float)), axis=-1)


def _graph(d, meta):
    """Nodes (UTM) and edges ``{node: [(other, length_m, road_id, line)]}`` of prior_roads.geojson."""
    to_xy = _utm(meta)
    nodes, edges = {}, {}
    for f in json.loads((d / "prior_roads.geojson").read_text())["features"]:
        xy = to_xy(*np.asarray(f["geometry"]["coordinates"], float).T)
        u, v, rid = f["properties"]["u"], f["properties"]["v"], f["properties"]["id"]
        nodes[u], nodes[v] = xy[0], xy[-1]
        length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        line = shapely.LineString(xy)
        edges.setdefault(u, []).append((v, length, rid, line))
        edges.setdefault(v, []).append((u, length, rid, line))
    return nodes, edges


def _shortest(edges, a, b, skip=frozenset()):
    """Dijkstra: (length_m, lines of the path) from node a to node b, skipping road ids in ``skip``."""
    best, prev, heap = {a: 0.0}, {}, [(0.0, a)]
    while heap:
        d, n = heapq.heappop(heap)
        if n == b:
            lines = []
            while n != a:
                n, line = prev[n]
                lines.append(line)
            return d, lines
        if d > best[n]:
            continue
        for m, length, rid, line in edges.get(n, []):
            if rid not in skip and d + length < best.get(m, math.inf):
                best[m], prev[m] = d + length, (n, line)
                heapq.heappush(heap, (d + length, m))
    return math.inf, []


def _node_at(nodes, xy):
    k = min(nodes, key=lambda n: math.dist(nodes[n], xy))
    assert math.dist(nodes[k], xy) < 1.0, "a rover endpoint is not at a road intersection"
    return k


def _point(meta, p):
    return _utm(meta)(p["lon_deg"], p["lat_deg"])


def test_fleet_keys_list_every_vehicle_and_the_first_is_the_legacy_one(worlds):
    m = _meta(worlds / "fleet")
    assert len(m["rovers"]) == ROVERS and len(m["copters"]) == COPTERS
    assert m["rovers"][0] == {"start": m["rover_start"], "goal": m["rover_goal"], "route": m["rover_route"]}
    assert m["copters"][0] == {"home": m["home"]}
    for r in m["rovers"]:
        assert set(r) == {"start", "goal", "route"} and set(r["route"]) == set(m["rover_route"])
        assert set(r["start"]) == set(r["goal"]) == {"lat_deg", "lon_deg"}
    for c in m["copters"]:
        assert set(c["home"]) == set(m["home"]) and c["home"]["alt_m"] == m["ground_alt_m"]


def test_every_rovers_prior_shortest_route_crosses_a_blockage(worlds):
    d = worlds / "fleet"
    m = _meta(d)
    nodes, edges = _graph(d, m)
    blocks = json.loads((d / "blockages.geojson").read_text())["features"]
    to_xy = _utm(m)
    polys = shapely.union_all([shapely.Polygon(to_xy(*np.asarray(b["geometry"]["coordinates"][0]).T))
                               for b in blocks])
    blocked = {b["properties"]["road_id"] for b in blocks}
    for r in m["rovers"]:
        a, b = _node_at(nodes, _point(m, r["start"])), _node_at(nodes, _point(m, r["goal"]))
        prior, lines = _shortest(edges, a, b)
        passable, _ = _shortest(edges, a, b, blocked)
        assert math.isfinite(prior) and math.isfinite(passable)
        assert passable > prior + 5.0, f"rover {r}: the prior shortest route is not blocked"
        assert shapely.union_all(lines).intersects(polys)
        assert r["route"]["detour"] is True and r["route"]["grid_truth_m"] > r["route"]["grid_prior_m"]
        assert r["route"]["graph_prior_m"] == pytest.approx(prior, rel=0.02)


def test_rover_starts_and_goals_are_apart(worlds):
    m = _meta(worlds / "fleet")
    starts = [_point(m, r["start"]) for r in m["rovers"]]
    goals = [_point(m, r["goal"]) for r in m["rovers"]]
    for i, j in itertools.permutations(range(len(starts)), 2):
        assert math.dist(starts[i], starts[j]) >= 10.0
        assert math.dist(starts[i], goals[j]) >= 10.0
        assert math.dist(goals[i], goals[j]) > 1.0


def test_copter_homes_are_40_m_apart_on_open_passable_road(worlds):
    d = worlds / "fleet"
    m = _meta(d)
    homes = [_point(m, c["home"]) for c in m["copters"]]
    for a, b in itertools.combinations(homes, 2):
        assert math.dist(a, b) >= 40.0
    truth = cv2.imread(str(d / "roads_truth.png"), cv2.IMREAD_GRAYSCALE)
    obst = cv2.imread(str(d / "obstacles.png"), cv2.IMREAD_UNCHANGED)
    inv = np.linalg.inv(np.asarray(m["ortho_px_to_crs"], float))
    og = m["obstacles_gsd_m"]
    for xy in homes[1:]:  # the first is the world's centre, wherever it falls
        col, row, _ = inv @ [xy[0], xy[1], 1.0]
        assert truth[int(round(row)), int(round(col))] == 255
        x_m, y_m = (col + 0.5) * m["gsd_m"], (row + 0.5) * m["gsd_m"]
        assert 30.0 <= x_m <= m["size_m"][0] - 30.0 and 30.0 <= y_m <= m["size_m"][1] - 30.0
        yy, xx = np.mgrid[: obst.shape[0], : obst.shape[1]]
        near = np.hypot((xx + 0.5) * og - x_m, (yy + 0.5) * og - y_m) <= 4.0
        assert not obst[near].any(), "an obstacle within 4 m of a copter home"


def test_fleet_is_deterministic_and_leaves_the_world_unchanged(worlds):
    fleet, again, default = (worlds / k for k in ("fleet", "again", "default"))
    assert _meta(fleet) == _meta(again)
    for name in ("ortho.png", "roads_truth.png", "obstacles.png", "prior_roads.geojson", "blockages.geojson"):
        assert (fleet / name).read_bytes() == (default / name).read_bytes(), name
    mf, md = _meta(fleet), _meta(default)
    for k in NEW_KEYS:
        mf.pop(k)
    assert len(md["rovers"]) == len(md["copters"]) == 1
    assert md["rovers"][0]["route"] == md["rover_route"] and md["copters"][0]["home"] == md["home"]
    assert mf == {k: v for k, v in md.items() if k not in NEW_KEYS}


def test_a_fleet_that_does_not_fit_is_refused_with_the_count(tmp_path):
    with pytest.raises(WorldError, match=r"room for \d+ copter homes only \(asked for 60"):
        generate_world(tmp_path / "w", seed=3, size_m=(300.0, 200.0), gsd_m=0.5, copters=60)
    with pytest.raises(WorldError, match="rovers and copters must be >= 1"):
        generate_world(tmp_path / "w", seed=3, size_m=(300.0, 200.0), gsd_m=0.5, rovers=0)
