"""Pure road-network and blockage generation for the synthetic disaster world.

Coordinates here are *raster metres*: ``x_m`` east from the world's west edge, ``y_m`` south
from its north edge (so pixel = metres / gsd - 0.5). Nothing here touches files or clocks;
randomness comes from the injected ``rng``.

The network is a jittered, rotated grid of intersections joined by curved streets (one main
avenue each way, 10-15 m wide; local 6-9 m; narrow 4-5.5 m; dirt 4-6 m), a few diagonal
streets and cul-de-sac spurs. Blockages are put on streets whose loss keeps the network
connected, so a detour always exists.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = [
    "Blockage",
    "NetworkParams",
    "Road",
    "RoadNetwork",
    "blob_polygon",
    "choose_blockages",
    "make_network",
    "offset_polyline",
    "point_at",
    "polyline_length_m",
    "resample_polyline",
    "road_graph",
    "trim_polyline",
]

FloatArr = npt.NDArray[np.float64]

ROAD_KINDS = {
    # kind: (width range m, surface)
    "main": ((10.0, 15.0), "asphalt"),
    "local": ((6.0, 9.0), "asphalt"),
    "narrow": ((4.0, 5.5), "asphalt"),
    "dirt": ((4.0, 6.0), "dirt"),
}


@dataclasses.dataclass(frozen=True)
class NetworkParams:
    """Knobs of the road network generator."""

    block_min_m: float = 110.0
    block_max_m: float = 170.0
    jitter_frac: float = 0.18
    max_rotation_deg: float = 25.0
    drop_prob: float = 0.16
    diagonal_prob: float = 0.07
    spur_per_km2: float = 6.0
    curve_frac: float = 0.10
    step_m: float = 4.0
    kind_weights: tuple[float, float, float] = (0.55, 0.2, 0.25)  # local, narrow, dirt


@dataclasses.dataclass(frozen=True, eq=False)
class Road:
    """One street between two network nodes."""

    id: int
    u: int
    v: int
    pts_m: FloatArr
    width_m: float
    kind: str

    @property
    def surface(self) -> str:
        """``"asphalt"`` or ``"dirt"``."""
        return ROAD_KINDS[self.kind][1]

    @property
    def length_m(self) -> float:
        """Centreline length in metres."""
        return polyline_length_m(self.pts_m)


@dataclasses.dataclass(frozen=True, eq=False)
class RoadNetwork:
    """Nodes (intersections, dead ends) and the streets between them."""

    nodes_m: FloatArr
    roads: tuple[Road, ...]
    size_m: tuple[float, float]

    def inside(self, p: FloatArr, margin_m: float = 0.0) -> bool:
        """Whether a point lies in the world with a margin."""
        w, h = self.size_m
        return bool(margin_m <= p[0] <= w - margin_m and margin_m <= p[1] <= h - margin_m)

    def routable_roads(self, margin_m: float = 8.0) -> list[Road]:
        """Roads whose whole centreline lies inside the world (usable by a rover)."""
        w, h = self.size_m
        out = []
        for r in self.roads:
            p = r.pts_m
            if (p[:, 0].min() >= margin_m and p[:, 1].min() >= margin_m
                    and p[:, 0].max() <= w - margin_m and p[:, 1].max() <= h - margin_m):
                out.append(r)
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class Blockage:
    """A place where a road is no longer passable."""

    id: int
    road_id: int
    kind: str  # debris | flood | trees
    centre_m: FloatArr
    polygon_m: FloatArr
    heading_rad: float


def polyline_length_m(pts: FloatArr) -> float:
    """Length of a polyline in its own units."""
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def _arclen(pts: FloatArr) -> FloatArr:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


def resample_polyline(pts: FloatArr, step_m: float) -> FloatArr:
    """Resample a polyline at (about) equal steps, keeping both ends."""
    s = _arclen(pts)
    n = max(2, int(math.ceil(s[-1] / step_m)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])], axis=1)


def point_at(pts: FloatArr, frac: float) -> tuple[FloatArr, float]:
    """Point and heading (rad, of the x/y tangent) at a fraction of the arc length."""
    s = _arclen(pts)
    t = frac * s[-1]
    p = np.array([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])])
    i = int(np.clip(np.searchsorted(s, t), 1, len(pts) - 1))
    d = pts[i] - pts[i - 1]
    return p, math.atan2(d[1], d[0])


def offset_polyline(pts: FloatArr, d_m: float) -> FloatArr:
    """Polyline shifted by ``d_m`` along its left normal (``(-ty, tx)`` in x/y)."""
    t = np.gradient(pts, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-9)[:, None]
    return pts + d_m * np.stack([-t[:, 1], t[:, 0]], axis=1)


def trim_polyline(pts: FloatArr, start_m: float, end_m: float) -> FloatArr | None:
    """Cut ``start_m`` off the start and ``end_m`` off the end; ``None`` if nothing is left."""
    s = _arclen(pts)
    a, b = start_m, s[-1] - end_m
    if b - a < 1.0:
        return None
    keep = (s > a) & (s < b)
    pa = np.array([np.interp(a, s, pts[:, 0]), np.interp(a, s, pts[:, 1])])
    pb = np.array([np.interp(b, s, pts[:, 0]), np.interp(b, s, pts[:, 1])])
    return np.vstack([pa, pts[keep], pb])


def _bezier(a: FloatArr, b: FloatArr, bend: float, step_m: float) -> FloatArr:
    d = b - a
    length = float(np.hypot(*d))
    normal = np.array([-d[1], d[0]]) / max(length, 1e-9)
    ctrl = (a + b) / 2 + normal * bend * length
    n = max(3, int(length / step_m) + 1)
    t = np.linspace(0, 1, n)[:, None]
    return (1 - t) ** 2 * a + 2 * (1 - t) * t * ctrl + t**2 * b


def _grid_nodes(rng: np.random.Generator, size_m: tuple[float, float], p: NetworkParams):
    w, h = size_m
    cap = min(w, h) / 2.5  # small (test) worlds still get a few blocks each way
    spacing = rng.uniform(min(p.block_min_m, 0.75 * cap), min(p.block_max_m, cap))
    ang = math.radians(rng.uniform(-p.max_rotation_deg, p.max_rotation_deg))
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    n = int(math.ceil(math.hypot(w, h) / 2 / spacing)) + 1
    ij = np.array([(i, j) for j in range(-n, n + 1) for i in range(-n, n + 1)], float)
    jit = rng.uniform(-p.jitter_frac, p.jitter_frac, ij.shape)
    shift = rng.uniform(0, 1, 2)
    pts = (ij + jit + shift) * spacing @ rot.T + np.array([w / 2, h / 2])
    pad = spacing * 0.75
    keep = (pts[:, 0] > -pad) & (pts[:, 0] < w + pad) & (pts[:, 1] > -pad) & (pts[:, 1] < h + pad)
    index = {(int(a), int(b)): k for k, ((a, b), ok) in enumerate(zip(ij, keep)) if ok}
    return pts, index, spacing, n


def _line_kinds(rng: np.random.Generator, n: int, p: NetworkParams) -> dict[tuple[str, int], str]:
    kinds = ("local", "narrow", "dirt")
    wts = np.asarray(p.kind_weights, float) / sum(p.kind_weights)
    out = {}
    for axis in ("row", "col"):
        mains = {int(rng.integers(-1, 2))}
        for k in range(-n, n + 1):
            out[(axis, k)] = "main" if k in mains else str(rng.choice(kinds, p=wts))
    return out


def make_network(
    rng: np.random.Generator, size_m: tuple[float, float], params: NetworkParams = NetworkParams()
) -> RoadNetwork:
    """Generate a curved, connected street network covering ``size_m`` (W, H metres).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of all randomness.
    size_m : (float, float)
        World width and height in metres.
    params : NetworkParams
        Generator knobs.

    Returns
    -------
    RoadNetwork
        Nodes and roads in raster metres (x east, y south from the north-west corner).
    """
    pts, index, spacing, n = _grid_nodes(rng, size_m, params)
    kinds = _line_kinds(rng, n, params)
    edges: list[tuple[int, int, str]] = []
    for (i, j), a in index.items():
        for (di, dj), axis, line in (((1, 0), "row", j), ((0, 1), "col", i)):
            b = index.get((i + di, j + dj))
            if b is None:
                continue
            kind = kinds[(axis, line)]
            if kind != "main" and rng.random() < params.drop_prob:
                continue
            if kind != "main" and rng.random() < 0.12:
                kind = str(rng.choice(["local", "narrow", "dirt"]))
            edges.append((a, b, kind))
    diag_cells = set()
    for (i, j), a in index.items():
        if rng.random() < params.diagonal_prob:
            flip = rng.random() < 0.5
            c0 = (i + (1 if flip else 0), j)
            c1 = (i + (0 if flip else 1), j + 1)
            if c0 in index and c1 in index:
                edges.append((index[c0], index[c1], str(rng.choice(["narrow", "dirt", "local"]))))
                diag_cells.add((i, j))
    nodes = [p for p in pts]
    _add_spurs(rng, size_m, params, index, pts, spacing, diag_cells, nodes, edges)
    roads = _shape_roads(rng, np.asarray(nodes), edges, params)
    return RoadNetwork(np.asarray(nodes), tuple(roads), (float(size_m[0]), float(size_m[1])))


def _add_spurs(rng, size_m, params, index, pts, spacing, diag_cells, nodes, edges) -> None:
    area_km2 = size_m[0] * size_m[1] / 1e6
    cells = [c for c in index if c not in diag_cells and (c[0] + 1, c[1] + 1) in index]
    if not cells:
        return
    count = int(rng.poisson(params.spur_per_km2 * area_km2))
    picks = rng.choice(len(cells), size=min(count, len(cells)), replace=False)
    for k in np.atleast_1d(picks):
        i, j = cells[int(k)]
        a = index[(i, j)]
        far = pts[index[(i + 1, j + 1)]]
        frac = rng.uniform(0.25, 0.4)
        end = pts[a] + (far - pts[a]) * frac
        nodes.append(end)
        edges.append((a, len(nodes) - 1, str(rng.choice(["narrow", "local", "dirt"]))))


def _shape_roads(rng, nodes: FloatArr, edges, params: NetworkParams) -> list[Road]:
    roads = []
    for k, (a, b, kind) in enumerate(edges):
        (lo, hi), _surface = ROAD_KINDS[kind]
        width = float(rng.uniform(lo, hi))
        curve = params.curve_frac * (0.4 if kind == "main" else (1.6 if kind == "dirt" else 1.0))
        bend = float(np.clip(rng.normal(0.0, curve), -1.8 * curve, 1.8 * curve))
        pts = _bezier(nodes[a], nodes[b], bend, params.step_m)
        if kind == "dirt":
            s = np.linspace(0, 1, len(pts))
            wiggle = 1.2 * np.sin(2 * math.pi * (s * rng.uniform(1, 3) + rng.random()))
            pts = pts + _normal(pts) * (wiggle * np.sin(math.pi * s))[:, None]
        roads.append(Road(k, int(a), int(b), pts, round(width, 2), kind))
    return roads


def _normal(pts: FloatArr) -> FloatArr:
    t = np.gradient(pts, axis=0)
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-9)[:, None]
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def road_graph(roads: list[Road], n_nodes: int, skip: set[int] = frozenset()):
    """Sparse symmetric adjacency (metres) over ``roads`` minus the ids in ``skip``."""
    rows, cols, vals = [], [], []
    for r in roads:
        if r.id in skip:
            continue
        rows += [r.u, r.v]
        cols += [r.v, r.u]
        vals += [r.length_m, r.length_m]
    return coo_matrix((vals, (rows, cols)), shape=(n_nodes, n_nodes)).tocsr()


def blob_polygon(rng: np.random.Generator, centre: FloatArr, r_min: float, r_mean: float, k: int = 18,
          smooth: int = 3) -> FloatArr:
    """Irregular star-shaped polygon (``k`` vertices) of mean radius ``r_mean``, never below ``r_min``."""
    ang = np.linspace(0, 2 * math.pi, k, endpoint=False) + rng.uniform(0, 0.3)
    harm = sum(rng.normal(0, 0.18 / h) * np.cos(h * ang + rng.uniform(0, 6.3)) for h in range(1, smooth + 1))
    r = np.maximum(r_mean * (1.0 + harm), r_min)
    return centre + np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)


def _blockage_polygon(rng, kind: str, centre: FloatArr, heading: float, width_m: float) -> FloatArr:
    half = width_m / 2
    if kind == "flood":
        return blob_polygon(rng, centre, half + 4.0, half + rng.uniform(9.0, 22.0), k=28, smooth=4)
    if kind == "debris":
        return blob_polygon(rng, centre, half + 1.5, half + rng.uniform(2.5, 6.0), k=20, smooth=3)
    along = rng.uniform(7.0, 12.0) / 2
    across = half + rng.uniform(2.5, 5.0)
    c, s = math.cos(heading), math.sin(heading)
    box = np.array([[-along, -across], [along, -across], [along, across], [-along, across]])
    return centre + box @ np.array([[c, s], [-s, c]])


def choose_blockages(
    rng: np.random.Generator, net: RoadNetwork, n: int, *, margin_m: float = 40.0
) -> list[Blockage]:
    """Pick ``n`` roads to block without disconnecting the routable network.

    Roads are chosen among those fully inside the world (``margin_m`` from the edges) and at
    least 60 m long; a road is only blocked if its ends stay connected through other roads.
    Fewer than ``n`` blockages are returned when the network has no more such roads.
    """
    routable = net.routable_roads()
    margin_m = min(margin_m, 0.12 * min(net.size_m))
    min_len = min(60.0, 0.2 * min(net.size_m))
    cands = [r for r in net.routable_roads(margin_m) if r.length_m >= min_len]
    order = rng.permutation(len(cands))
    blocked: set[int] = set()
    out: list[Blockage] = []
    kinds = ("debris", "flood", "trees")
    for k in order:
        if len(out) >= n:
            break
        r = cands[int(k)]
        g = road_graph(routable, len(net.nodes_m), blocked | {r.id})
        _, lab = connected_components(g, directed=False)
        if lab[r.u] != lab[r.v]:
            continue
        kind = kinds[len(out) % 3] if len(out) < 3 else str(rng.choice(kinds))
        centre, heading = point_at(r.pts_m, float(rng.uniform(0.35, 0.65)))
        poly = _blockage_polygon(rng, kind, centre, heading, r.width_m)
        blocked.add(r.id)
        out.append(Blockage(len(out) + 1, r.id, kind, centre, poly, heading))
    return out
