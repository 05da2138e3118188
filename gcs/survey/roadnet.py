"""Prior road networks (GeoJSON LineStrings, OpenStreetMap XML / PBF) as a graph in UTM metres.

Every polyline vertex is a graph node and every pair of consecutive vertices a
straight edge, in the local UTM frame of the network (:class:`gcs.geo.crs.LocalFrame`,
``always_xy``). OpenStreetMap ways are joined at shared node ids (so bridges
stay apart); GeoJSON lines are noded with shapely at every crossing and shared
vertex (at-grade roads, as a prior map without ids must be read).

OSM is read with pyosmium (``osmium``): ``.osm``, ``.osm.bz2``, ``.osm.gz`` and
``.osm.pbf``. Way nodes outside an extract (no location) split the way.

Examples
--------
>>> import json
>>> gj = {"type": "FeatureCollection", "features": [
...     {"type": "Feature", "properties": {}, "geometry": {"type": "LineString",
...      "coordinates": [[10.0, 48.0], [10.001, 48.0]]}},
...     {"type": "Feature", "properties": {}, "geometry": {"type": "LineString",
...      "coordinates": [[10.0005, 47.9995], [10.0005, 48.0005]]}}]}
>>> net = parse_geojson_roads(json.dumps(gj))
>>> net.n_nodes, net.n_edges              # the crossing becomes a shared node
(5, 4)
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import pathlib
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from gcs.geo.crs import LocalFrame

__all__ = [
    "DRIVABLE_HIGHWAYS",
    "RoadNetwork",
    "RoadNetworkError",
    "RoadParams",
    "Snap",
    "load_road_network",
    "parse_geojson_roads",
    "read_osm_roads",
]

logger = logging.getLogger(__name__)

#: OSM ``highway`` values a car-like rover can use (OSM wiki "Key:highway").
DRIVABLE_HIGHWAYS = frozenset(
    {
        "motorway", "trunk", "primary", "secondary", "tertiary", "unclassified", "residential",
        "motorway_link", "trunk_link", "primary_link", "secondary_link", "tertiary_link",
        "living_street", "service", "road", "track",
    }
)


class RoadNetworkError(ValueError):
    """A road file or network that cannot be used, with where it went wrong.

    Attributes
    ----------
    path : str or None
        The file.
    field : str or None
        The feature/way/field (e.g. ``"features[3].geometry"``).
    """

    def __init__(self, message: str, *, path: str | None = None, field: str | None = None) -> None:
        where = ": ".join(p for p in (path, field) if p)
        super().__init__(f"{where}: {message}" if where else message)
        self.path = path
        self.field = field


@dataclasses.dataclass(frozen=True)
class RoadParams:
    """How roads are read.

    Parameters
    ----------
    highways : frozenset of str or None
        OSM ``highway`` values kept (None keeps every way with a ``highway`` tag).
        GeoJSON features are filtered only when they carry a ``highway`` property.
    node_tolerance_m : float
        GeoJSON vertices closer than this are merged into one node.
    """

    highways: frozenset[str] | None = DRIVABLE_HIGHWAYS
    node_tolerance_m: float = 0.5


@dataclasses.dataclass(frozen=True)
class Snap:
    """A point snapped onto the network: nearest edge, where on it, how far."""

    edge: int
    t: float
    xy_m: tuple[float, float]
    distance_m: float


@dataclasses.dataclass(frozen=True, eq=False)
class RoadNetwork:
    """An undirected road graph in a projected metric CRS.

    Attributes
    ----------
    epsg : int
        The projected CRS (UTM) of ``xy_m``.
    xy_m : (N, 2) float array
        Node easting/northing.
    edges : (E, 2) int array
        Node index pairs (``u < v``, unique).
    road_id : tuple of str
        The source feature/way id of each edge.
    source : str
        Where it was read from.
    """

    epsg: int
    xy_m: npt.NDArray[np.float64]
    edges: npt.NDArray[np.int64]
    road_id: tuple[str, ...]
    source: str = ""

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return int(self.xy_m.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of edges."""
        return int(self.edges.shape[0])

    @property
    def frame(self) -> LocalFrame:
        """The metric frame, with lon/lat conversions."""
        return LocalFrame(self.epsg)

    @property
    def lengths_m(self) -> npt.NDArray[np.float64]:
        """Edge lengths."""
        a, b = self.xy_m[self.edges[:, 0]], self.xy_m[self.edges[:, 1]]
        return np.hypot(*(b - a).T)

    @property
    def total_length_m(self) -> float:
        """Sum of the edge lengths."""
        return float(self.lengths_m.sum())

    def graph(self) -> csr_matrix:
        """Symmetric sparse adjacency with edge lengths as weights (for scipy.sparse.csgraph)."""
        n = self.n_nodes
        w = np.maximum(self.lengths_m, 1e-6)
        u, v = self.edges[:, 0], self.edges[:, 1]
        return csr_matrix((np.concatenate((w, w)), (np.concatenate((u, v)), np.concatenate((v, u)))), shape=(n, n))

    def components(self) -> npt.NDArray[np.int64]:
        """Connected-component label of each node."""
        _, labels = connected_components(self.graph(), directed=False)
        return labels.astype(np.int64)

    def to_xy(self, lon_deg: npt.ArrayLike, lat_deg: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Project lon/lat to an ``(..., 2)`` array in the network's frame."""
        e, n = self.frame.to_xy(lon_deg, lat_deg)
        return np.stack((e, n), axis=-1)

    def to_lonlat(self, xy_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Unproject ``(..., 2)`` metres to ``(..., 2)`` (lon, lat) degrees."""
        p = np.asarray(xy_m, float)
        lon, lat = self.frame.to_lonlat(p[..., 0], p[..., 1])
        return np.stack((lon, lat), axis=-1)

    def snap(self, xy_m: Sequence[float]) -> Snap:
        """Nearest point of the network to ``xy_m``."""
        if self.n_edges == 0:
            raise RoadNetworkError("the road network has no edges", path=self.source or None)
        p = np.asarray(xy_m, float)
        a, b = self.xy_m[self.edges[:, 0]], self.xy_m[self.edges[:, 1]]
        ab = b - a
        den = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
        q = a + t[:, None] * ab
        d = np.hypot(*(q - p).T)
        k = int(np.argmin(d))
        return Snap(k, float(t[k]), (float(q[k, 0]), float(q[k, 1])), float(d[k]))

    def with_node_at(self, snap: Snap) -> tuple[RoadNetwork, int]:
        """Return a network with a node at the snapped point (splitting its edge) and its index."""
        u, v = (int(x) for x in self.edges[snap.edge])
        if snap.t <= 1e-9 or self._near(u, snap.xy_m):
            return self, u
        if snap.t >= 1 - 1e-9 or self._near(v, snap.xy_m):
            return self, v
        new = self.n_nodes
        xy = np.vstack((self.xy_m, [snap.xy_m]))
        keep = np.ones(self.n_edges, bool)
        keep[snap.edge] = False
        edges = np.vstack((self.edges[keep], [[u, new], [v, new]]))
        rid = tuple(r for r, k in zip(self.road_id, keep) if k) + (self.road_id[snap.edge],) * 2
        return RoadNetwork(self.epsg, xy, edges.astype(np.int64), rid, self.source), new

    def _near(self, node: int, xy: tuple[float, float]) -> bool:
        return bool(np.hypot(*(self.xy_m[node] - np.asarray(xy))) < 1e-3)

    def without_edges(self, mask: npt.NDArray[np.bool_]) -> RoadNetwork:
        """Return a copy with the edges where ``mask`` is True removed (nodes kept)."""
        keep = ~np.asarray(mask, bool)
        rid = tuple(r for r, k in zip(self.road_id, keep) if k)
        return RoadNetwork(self.epsg, self.xy_m, self.edges[keep], rid, self.source)

    def subdivided(self, max_len_m: float) -> RoadNetwork:
        """Return a copy whose edges are at most ``max_len_m`` long (longer ones cut into equal
        pieces, with new nodes between them), so that taking out the edges near a point takes out
        only a short piece of road, not the whole segment between two vertices."""
        if not max_len_m > 0:
            raise ValueError(f"max_len_m must be > 0, got {max_len_m}")
        lengths = self.lengths_m
        parts = np.maximum(1, np.ceil(lengths / max_len_m).astype(np.int64))
        if int(parts.max(initial=1)) == 1:
            return self
        xy, edges, rid = [self.xy_m], [], []
        nxt = self.n_nodes
        for (u, v), k, r in zip(self.edges.tolist(), parts.tolist(), self.road_id):
            if k == 1:
                edges.append((u, v))
                rid.append(r)
                continue
            t = np.arange(1, k)[:, None] / k
            xy.append(self.xy_m[u] + t * (self.xy_m[v] - self.xy_m[u]))
            chain = [u, *range(nxt, nxt + k - 1), v]
            nxt += k - 1
            edges += [(min(a, b), max(a, b)) for a, b in itertools.pairwise(chain)]
            rid += [r] * k
        return RoadNetwork(self.epsg, np.vstack(xy), np.asarray(edges, np.int64).reshape(-1, 2), tuple(rid),
                           self.source)

    def polylines_lonlat(self) -> list[list[tuple[float, float]]]:
        """Edges as two-point lon/lat lines (for GeoJSON output)."""
        ll = self.to_lonlat(self.xy_m)
        return [[tuple(ll[u]), tuple(ll[v])] for u, v in self.edges.tolist()]


# ----------------------------------------------------------------------------- building


def _build(
    lines_lonlat: Sequence[tuple[str, npt.NDArray[np.float64], Sequence[object] | None]],
    *,
    source: str,
    tolerance_m: float,
) -> RoadNetwork:
    """Build a network from ``(road_id, (k, 2) lon/lat, node_keys or None)`` polylines."""
    if not lines_lonlat:
        raise RoadNetworkError("no roads found (empty network after filtering)", path=source or None)
    allpts = np.vstack([ll for _, ll, _ in lines_lonlat])
    lon0, lat0 = (allpts.min(axis=0) + allpts.max(axis=0)) / 2.0
    frame = LocalFrame.around(float(lon0), float(lat0))
    index: dict[object, int] = {}
    xy_nodes: list[tuple[float, float]] = []
    edge_set: dict[tuple[int, int], str] = {}
    for rid, ll, keys in lines_lonlat:
        e, n = frame.to_xy(ll[:, 0], ll[:, 1])
        ids = []
        for i, (x, y) in enumerate(zip(e.tolist(), n.tolist())):
            key = keys[i] if keys is not None else (round(x / tolerance_m), round(y / tolerance_m))
            if key not in index:
                index[key] = len(xy_nodes)
                xy_nodes.append((x, y))
            ids.append(index[key])
        for a, b in zip(ids[:-1], ids[1:]):
            if a != b:
                edge_set.setdefault((min(a, b), max(a, b)), rid)
    if not edge_set:
        raise RoadNetworkError("no road segments (every line has fewer than two distinct points)",
                               path=source or None)
    edges = np.array(list(edge_set), dtype=np.int64)
    return RoadNetwork(frame.epsg, np.asarray(xy_nodes, float), edges, tuple(edge_set.values()), source)


def _node_geojson_lines(
    lines: list[tuple[str, npt.NDArray[np.float64]]], tolerance_m: float
) -> list[tuple[str, npt.NDArray[np.float64], None]]:
    """Split lon/lat lines at every crossing (shapely noding in a metric frame)."""
    import shapely

    allpts = np.vstack([ll for _, ll in lines])
    lon0, lat0 = (allpts.min(axis=0) + allpts.max(axis=0)) / 2.0
    frame = LocalFrame.around(float(lon0), float(lat0))
    geoms = []
    for _, ll in lines:
        e, n = frame.to_xy(ll[:, 0], ll[:, 1])
        geoms.append(shapely.LineString(np.column_stack((e, n))))
    tree = shapely.STRtree(geoms)
    out: list[tuple[str, npt.NDArray[np.float64], None]] = []
    for i, (rid, _) in enumerate(lines):
        g = geoms[i]
        others = [geoms[j] for j in tree.query(g, predicate="intersects") if j != i]
        if others:
            cut = shapely.intersection(g, shapely.union_all(others))
            pts = shapely.get_coordinates(cut)
            g = _insert_vertices(g, pts, tolerance_m)
        xy = shapely.get_coordinates(g)
        lon, lat = frame.to_lonlat(xy[:, 0], xy[:, 1])
        out.append((rid, np.column_stack((lon, lat)), None))
    return out


def _insert_vertices(line: object, pts: npt.NDArray[np.float64], tolerance_m: float) -> object:
    """Add the crossing points ``pts`` to ``line`` as vertices at their positions along it."""
    import shapely

    coords = shapely.get_coordinates(line)
    if pts.size == 0:
        return line
    base = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(coords, axis=0).T))))
    pos = shapely.line_locate_point(line, shapely.points(pts))
    keep = np.min(np.abs(pos[:, None] - base[None, :]), axis=1) > tolerance_m * 0.5
    allpos = np.concatenate((base, pos[keep]))
    allxy = np.vstack((coords, pts[keep]))
    order = np.argsort(allpos, kind="stable")
    return shapely.LineString(allxy[order])


# ----------------------------------------------------------------------------- GeoJSON


def _geojson_lines(obj: object, source: str, params: RoadParams) -> list[tuple[str, npt.NDArray[np.float64]]]:
    if not isinstance(obj, dict):
        raise RoadNetworkError("top level is not a GeoJSON object", path=source)
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise RoadNetworkError("'features' must be a list", path=source, field="features")
    elif kind == "Feature":
        features = [obj]
    elif kind in ("LineString", "MultiLineString", "GeometryCollection"):
        features = [{"type": "Feature", "properties": {}, "geometry": obj}]
    else:
        raise RoadNetworkError(f"unsupported GeoJSON type {kind!r}", path=source, field="type")
    lines: list[tuple[str, npt.NDArray[np.float64]]] = []
    for i, feat in enumerate(features):
        field = f"features[{i}]"
        if not isinstance(feat, dict):
            raise RoadNetworkError("feature is not an object", path=source, field=field)
        props = feat.get("properties") or {}
        hw = props.get("highway") if isinstance(props, dict) else None
        if hw is not None and params.highways is not None and hw not in params.highways:
            continue
        rid = str(props.get("id", feat.get("id", i))) if isinstance(props, dict) else str(i)
        for ll in _geometry_lines(feat.get("geometry"), source, f"{field}.geometry"):
            lines.append((rid, ll))
    return lines


def _geometry_lines(geom: object, source: str, field: str) -> Iterable[npt.NDArray[np.float64]]:
    if geom is None:
        return []
    if not isinstance(geom, dict):
        raise RoadNetworkError("geometry is not an object", path=source, field=field)
    kind, coords = geom.get("type"), geom.get("coordinates")
    if kind == "LineString":
        return [_coords(coords, source, f"{field}.coordinates")]
    if kind == "MultiLineString":
        if not isinstance(coords, list):
            raise RoadNetworkError("coordinates must be a list of lines", path=source, field=f"{field}.coordinates")
        return [_coords(c, source, f"{field}.coordinates[{j}]") for j, c in enumerate(coords)]
    if kind == "GeometryCollection":
        out: list[npt.NDArray[np.float64]] = []
        for j, g in enumerate(geom.get("geometries") or []):
            out.extend(_geometry_lines(g, source, f"{field}.geometries[{j}]"))
        return out
    return []  # points/polygons are not roads


def _coords(coords: object, source: str, field: str) -> npt.NDArray[np.float64]:
    try:
        arr = np.asarray(coords, dtype=float)
    except (TypeError, ValueError):
        raise RoadNetworkError("coordinates are not numbers", path=source, field=field) from None
    if arr.ndim != 2 or arr.shape[0] < 2 or arr.shape[1] < 2:
        raise RoadNetworkError(f"a LineString needs >= 2 [lon, lat] positions, got shape {arr.shape}",
                               path=source, field=field)
    arr = arr[:, :2]
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr[:, 0]) > 180) or np.any(np.abs(arr[:, 1]) > 90):
        raise RoadNetworkError("positions must be [lon, lat] in degrees", path=source, field=field)
    return arr


def parse_geojson_roads(text: str, *, source: str = "<geojson>", params: RoadParams = RoadParams()) -> RoadNetwork:
    """Build a network from GeoJSON text (LineString / MultiLineString features, lon/lat)."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RoadNetworkError(f"invalid JSON: {exc.msg}", path=source, field=f"line {exc.lineno}") from None
    lines = _geojson_lines(obj, source, params)
    if not lines:
        raise RoadNetworkError("no LineString roads in the file", path=source)
    return _build(_node_geojson_lines(lines, params.node_tolerance_m), source=source,
                  tolerance_m=params.node_tolerance_m)


# ----------------------------------------------------------------------------- OpenStreetMap


def read_osm_roads(path: str | pathlib.Path, *, params: RoadParams = RoadParams()) -> RoadNetwork:
    """Read the ``highway=*`` ways of an OSM file (XML, .bz2/.gz, PBF) with pyosmium."""
    import osmium

    source = str(path)
    lines: list[tuple[str, npt.NDArray[np.float64], Sequence[object] | None]] = []
    try:
        fp = osmium.FileProcessor(source).with_locations().with_filter(osmium.filter.KeyFilter("highway"))
        for obj in fp:
            if not obj.is_way():
                continue
            hw = obj.tags.get("highway")
            if params.highways is not None and hw not in params.highways:
                continue
            if obj.tags.get("area") == "yes":
                continue
            lines.extend(_way_pieces(obj))
    except RuntimeError as exc:  # libosmium parse errors
        raise RoadNetworkError(f"cannot read OSM data: {exc}", path=source) from None
    if not lines:
        if params.highways is None:
            kept = "highway=*"
        elif params.highways == DRIVABLE_HIGHWAYS:
            kept = "drivable highway"
        else:
            kept = "highway=" + "|".join(sorted(params.highways))
        raise RoadNetworkError(f"no {kept} ways in the file (empty road network)", path=source)
    return _build(lines, source=source, tolerance_m=params.node_tolerance_m)


def _way_pieces(way: object) -> list[tuple[str, npt.NDArray[np.float64], list[object]]]:
    """Split a way at nodes without a location (outside the extract)."""
    pieces: list[tuple[str, npt.NDArray[np.float64], list[object]]] = []
    cur_ll: list[tuple[float, float]] = []
    cur_ids: list[object] = []
    rid = f"way/{way.id}"  # type: ignore[attr-defined]
    for nd in way.nodes:  # type: ignore[attr-defined]
        loc = nd.location
        if loc.valid():
            cur_ll.append((loc.lon, loc.lat))
            cur_ids.append(nd.ref)
            continue
        if len(cur_ll) >= 2:
            pieces.append((rid, np.asarray(cur_ll), cur_ids))
        cur_ll, cur_ids = [], []
    if len(cur_ll) >= 2:
        pieces.append((rid, np.asarray(cur_ll), cur_ids))
    return pieces


def load_road_network(path: str | pathlib.Path, *, params: RoadParams = RoadParams()) -> RoadNetwork:
    """Load a road file by its extension: ``.geojson``/``.json`` or OSM ``.osm[.bz2|.gz]``/``.pbf``.

    Raises
    ------
    RoadNetworkError
        Unreadable file, unknown format, malformed feature (named) or no roads.
    """
    p = pathlib.Path(path)
    name = p.name.lower()
    if not p.is_file():
        raise RoadNetworkError("file not found", path=str(p))
    if name.endswith((".geojson", ".json")):
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise RoadNetworkError(f"cannot read: {exc}", path=str(p)) from None
        net = parse_geojson_roads(text, source=str(p), params=params)
    elif name.endswith((".osm", ".osm.bz2", ".osm.gz", ".pbf", ".osm.pbf", ".xml")):
        net = read_osm_roads(p, params=params)
    else:
        raise RoadNetworkError("unknown road file type (use .geojson, .osm, .osm.bz2 or .osm.pbf)", path=str(p))
    logger.info("roadnet: %s: %d nodes, %d edges, %.0f m of road", p.name, net.n_nodes, net.n_edges,
                net.total_length_m)
    return net
