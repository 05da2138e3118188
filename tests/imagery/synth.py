"""Synthetic geotagged sequences with exact truth, built from a real aerial tile set.

A north-up "ortho" is assembled from ``roads_eth_cil`` tiles (upscaled), and
640x480 frames are rendered from it by the exact pinhole + attitude model of
INTERFACES.md §3 (camera strapped to the body, ZYX NED attitude), then written
as JPEGs with piexif EXIF GPS and a DJI-style XMP packet, like ``sitl``'s
camera. Truth (``H_ortho_to_image``) is returned, never written where the code
under test reads.
"""

from __future__ import annotations

import dataclasses
import pathlib

import cv2
import numpy as np
import piexif
from scipy.spatial.transform import Rotation

from gcs.geo.crs import LocalFrame

# INTERFACES.md §3, written out independently of gcs.imagery.nadir: columns are the
# camera's image x (= body +y), image y (= body -x) and optical axis (= body +z) in body axes.
_BODY_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

ORIGIN_LONLAT = (-91.994, 46.8426)


@dataclasses.dataclass
class Ortho:
    image: np.ndarray
    gsd_m: float
    e0_m: float
    n0_m: float
    frame: LocalFrame


@dataclasses.dataclass
class Shot:
    path: pathlib.Path
    H_ortho_to_image: np.ndarray
    true_en_m: tuple[float, float]
    exif_en_m: tuple[float, float]
    K: np.ndarray


def make_ortho(tiles_dir: pathlib.Path, *, grid=(4, 2), upscale=2.0, gsd_m=0.1) -> Ortho:
    files = sorted(tiles_dir.glob("*.png"))[: grid[0] * grid[1]]
    rows = []
    for r in range(grid[1]):
        rows.append(np.hstack([cv2.imread(str(files[r * grid[0] + c])) for c in range(grid[0])]))
    img = np.vstack(rows)
    img = cv2.resize(img, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_CUBIC)
    fr = LocalFrame.around(*ORIGIN_LONLAT)
    e0, n0 = fr.to_xy(*ORIGIN_LONLAT)
    return Ortho(img, gsd_m, float(e0), float(n0), fr)


def _dms(v: float):
    v = abs(v)
    d = int(v)
    m = int((v - d) * 60)
    s = (v - d - m / 60) * 3600
    return ((d, 1), (m, 1), (round(s * 1e6), 1_000_000))


def exif_bytes(lat, lon, alt_msl, *, img_idx=1, f_mm=4.0, px_per_mm=125.0, w=640, h=480, t_s=1_700_000_000.0):
    tt = __import__("time").gmtime(t_s)
    gps = {
        piexif.GPSIFD.GPSLatitudeRef: b"N" if lat >= 0 else b"S",
        piexif.GPSIFD.GPSLatitude: _dms(lat),
        piexif.GPSIFD.GPSLongitudeRef: b"E" if lon >= 0 else b"W",
        piexif.GPSIFD.GPSLongitude: _dms(lon),
        piexif.GPSIFD.GPSAltitudeRef: 0,
        piexif.GPSIFD.GPSAltitude: (round(alt_msl * 100), 100),
        piexif.GPSIFD.GPSTimeStamp: ((tt.tm_hour, 1), (tt.tm_min, 1), (round((tt.tm_sec + t_s % 1) * 1000), 1000)),
        piexif.GPSIFD.GPSDateStamp: __import__("time").strftime("%Y:%m:%d", tt).encode(),
    }
    exif = {
        piexif.ExifIFD.DateTimeOriginal: __import__("time").strftime("%Y:%m:%d %H:%M:%S", tt).encode(),
        piexif.ExifIFD.FocalLength: (int(f_mm * 100), 100),
        piexif.ExifIFD.FocalPlaneXResolution: (int(px_per_mm * 100), 100),
        piexif.ExifIFD.FocalPlaneYResolution: (int(px_per_mm * 100), 100),
        piexif.ExifIFD.FocalPlaneResolutionUnit: 4,
        piexif.ExifIFD.PixelXDimension: w,
        piexif.ExifIFD.PixelYDimension: h,
    }
    zeroth = {piexif.ImageIFD.Make: b"ArduSim", piexif.ImageIFD.Model: b"SimCam 640",
              piexif.ImageIFD.ImageDescription: f"img_idx={img_idx}".encode()}
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps})


def xmp_packet(alt_msl, alt_rel, roll, pitch, yaw) -> bytes:
    body = (
        '<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
        '<rdf:Description rdf:about="" xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/" '
        f'drone-dji:AbsoluteAltitude="{alt_msl:+.2f}" drone-dji:RelativeAltitude="{alt_rel:+.2f}" '
        f'drone-dji:FlightRollDegree="{roll:+.2f}" drone-dji:FlightPitchDegree="{pitch:+.2f}" '
        f'drone-dji:FlightYawDegree="{yaw:+.2f}" drone-dji:GimbalRollDegree="{roll:+.2f}" '
        f'drone-dji:GimbalPitchDegree="{pitch - 90:+.2f}" drone-dji:GimbalYawDegree="{yaw:+.2f}"/>'
        "</rdf:RDF></x:xmpmeta>"
    )
    return b"http://ns.adobe.com/xap/1.0/\x00" + body.encode()


def insert_app1(jpeg: bytes, payload: bytes) -> bytes:
    seg = b"\xff\xe1" + (len(payload) + 2).to_bytes(2, "big") + payload
    return jpeg[:2] + seg + jpeg[2:]


def _grid_convergence_deg(o: Ortho, en_m) -> float:
    lon, lat = o.frame.to_lonlat(*en_m)
    e, n = o.frame.to_xy([float(lon)] * 2, [float(lat), float(lat) + 1e-4])
    return float(np.degrees(np.arctan2(e[1] - e[0], n[1] - n[0])))


def h_ortho_to_image(o: Ortho, K, en_m, alt_agl_m, rpy_deg):
    """Truth ortho px -> image px; the yaw is from true north (INTERFACES.md §3), the ortho is UTM."""
    yaw_grid = rpy_deg[2] + _grid_convergence_deg(o, en_m)
    r_wb = Rotation.from_euler("ZYX", [yaw_grid, rpy_deg[1], rpy_deg[0]], degrees=True).as_matrix()
    r_cw = (r_wb @ _BODY_CAM).T
    g = o.gsd_m
    # ortho (c, r, 1) -> world NED minus camera centre
    a = np.array([[0.0, -g, o.n0_m - en_m[1]], [g, 0.0, o.e0_m - en_m[0]], [0.0, 0.0, alt_agl_m]])
    h = np.asarray(K, float) @ r_cw @ a
    return h / h[2, 2]


def lawnmower(o: Ortho, *, n_lines=3, per_line=18, step_m=10.0, line_gap_m=35.0, start_m=(45.0, 45.0)):
    """Poses (E, N offsets from the ortho's top-left, yaw) of an E-W lawnmower."""
    poses = []
    for li in range(n_lines):
        for k in range(per_line):
            kk = k if li % 2 == 0 else per_line - 1 - k
            x = start_m[0] + kk * step_m
            y = start_m[1] + li * line_gap_m
            poses.append((x, y, 90.0 if li % 2 == 0 else 270.0))
    return poses


def render_sequence(o: Ortho, out_dir: pathlib.Path, poses, *, rng, alt_agl_m=60.0, ground_msl_m=200.0,
                    size=(640, 480), f_px=500.0, gps_noise_m=2.0, att_sigma_deg=2.0, att_tag_noise_deg=0.2,
                    quality=90, xmp=True) -> list[Shot]:
    out_dir.mkdir(parents=True, exist_ok=True)
    w, h = size
    K = np.array([[f_px, 0, (w - 1) / 2], [0, f_px, (h - 1) / 2], [0, 0, 1.0]])
    shots = []
    for i, (x_m, y_m, yaw) in enumerate(poses, start=1):
        en = (o.e0_m + x_m, o.n0_m - y_m)
        rpy = (float(rng.normal(0, att_sigma_deg)), float(rng.normal(0, att_sigma_deg)), yaw + float(rng.normal(0, att_sigma_deg)))
        H = h_ortho_to_image(o, K, en, alt_agl_m, rpy)
        img = cv2.warpPerspective(o.image, H, (w, h), flags=cv2.INTER_LINEAR)
        _, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        ex_en = (en[0] + float(rng.normal(0, gps_noise_m)), en[1] + float(rng.normal(0, gps_noise_m)))
        lon, lat = o.frame.to_lonlat(*ex_en)
        tag_rpy = [v + float(rng.normal(0, att_tag_noise_deg)) for v in rpy]
        data = jpg.tobytes()
        if xmp:
            data = insert_app1(data, xmp_packet(ground_msl_m + alt_agl_m, alt_agl_m, *tag_rpy))
        data = _with_exif(data, exif_bytes(float(lat), float(lon), ground_msl_m + alt_agl_m, img_idx=i,
                                           f_mm=f_px / 125.0, w=w, h=h, t_s=1_700_000_000.0 + i))
        p = out_dir / f"IMG_{i:05d}.jpg"
        p.write_bytes(data)
        shots.append(Shot(p, H, en, ex_en, K))
    return shots


def _with_exif(jpeg: bytes, exif: bytes) -> bytes:
    out = __import__("io").BytesIO()
    piexif.insert(exif, jpeg, out)
    return out.getvalue()


_XMP_HDR = b"http://ns.adobe.com/xap/1.0/\x00"


def _xmp_payload(data: bytes) -> bytes | None:
    i = data.find(_XMP_HDR)
    if i < 0:
        return None
    j = data.find(b"</x:xmpmeta>", i) + len(b"</x:xmpmeta>")
    return data[i:j]


def strip_xmp(data: bytes) -> bytes:
    """The same JPEG without its XMP APP1 segment."""
    i = data.find(_XMP_HDR)
    if i < 0:
        return data
    start = i - 4  # FF E1 + length
    length = int.from_bytes(data[start + 2 : start + 4], "big")
    return data[:start] + data[start + 2 + length :]


def replace_pixels(data: bytes, img: np.ndarray, quality: int = 90) -> bytes:
    """A new JPEG of ``img`` carrying the EXIF and XMP of ``data``."""
    jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()
    xmp = _xmp_payload(data)
    if xmp is not None:
        jpg = insert_app1(jpg, xmp)
    return _with_exif(jpg, piexif.dump(piexif.load(data)))


def shift_gps(data: bytes, o: Ortho, de_m: float, dn_m: float) -> bytes:
    """The same JPEG with its EXIF GPS position moved by (de, dn) metres."""
    ex = piexif.load(data)
    g = ex["GPS"]
    lat = sum(a / b / 60**k for k, (a, b) in enumerate(g[piexif.GPSIFD.GPSLatitude]))
    lon = -sum(a / b / 60**k for k, (a, b) in enumerate(g[piexif.GPSIFD.GPSLongitude]))
    e, n = o.frame.to_xy(lon, lat)
    lon2, lat2 = o.frame.to_lonlat(float(e) + de_m, float(n) + dn_m)
    g[piexif.GPSIFD.GPSLatitude] = _dms(float(lat2))
    g[piexif.GPSIFD.GPSLongitude] = _dms(float(lon2))
    ex.pop("thumbnail", None)
    out = __import__("io").BytesIO()
    piexif.insert(piexif.dump(ex), data, out)
    return out.getvalue()


def with_xmp(data: bytes, **changes: float) -> bytes:
    """The same JPEG with its XMP packet rewritten (``alt_msl``, ``alt_rel``, ``roll``, ``pitch``, ``yaw`` changed)."""
    from gcs.imagery.exif import parse_xmp

    x = parse_xmp(data)
    vals = {"alt_msl": x["AbsoluteAltitude"], "alt_rel": x["RelativeAltitude"], "roll": x["FlightRollDegree"],
            "pitch": x["FlightPitchDegree"], "yaw": x["FlightYawDegree"]}
    vals.update(changes)
    bare = strip_xmp(data)
    i = bare.find(b"\xff\xe1")  # after the EXIF APP1 (piexif puts it first)
    seg_len = int.from_bytes(bare[i + 2 : i + 4], "big")
    j = i + 2 + seg_len
    pkt = xmp_packet(vals["alt_msl"], vals["alt_rel"], vals["roll"], vals["pitch"], vals["yaw"])
    return bare[:j] + b"\xff\xe1" + (len(pkt) + 2).to_bytes(2, "big") + pkt + bare[j:]


def set_gps(data: bytes, lat: float, lon: float) -> bytes:
    """The same JPEG with its EXIF GPS position replaced (latitude/longitude and their hemispheres)."""
    ex = piexif.load(data)
    g = ex["GPS"]
    g[piexif.GPSIFD.GPSLatitude], g[piexif.GPSIFD.GPSLatitudeRef] = _dms(lat), b"N" if lat >= 0 else b"S"
    g[piexif.GPSIFD.GPSLongitude], g[piexif.GPSIFD.GPSLongitudeRef] = _dms(lon), b"E" if lon >= 0 else b"W"
    ex.pop("thumbnail", None)
    out = __import__("io").BytesIO()
    piexif.insert(piexif.dump(ex), data, out)
    return out.getvalue()


def lag_gps(datas: list[bytes], truths: list[dict], lag_s: float) -> list[bytes]:
    """sitl frames whose GPS reports where the camera was ``lag_s`` before the exposure (their GPS noise kept).

    ``truths`` are the frames' truth files (``time_usec``, ``lat_deg``/``lon_deg``, ``exif_*``), in flight
    order; the flight path runs straight between the frames, and on along the first and last legs.
    """
    t = np.array([tr["time_usec"] for tr in truths], float) * 1e-6
    ll = np.array([[tr["lat_deg"], tr["lon_deg"]] for tr in truths], float)

    def at(tq: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(t, tq) - 1, 0, len(t) - 2))  # the leg holding tq (or the end legs)
        return ll[k] + (tq - t[k]) / (t[k + 1] - t[k]) * (ll[k + 1] - ll[k])

    out = []
    for d, tr, tk, p in zip(datas, truths, t, ll):
        shift = at(tk - lag_s) - p
        out.append(set_gps(d, tr["exif_lat_deg"] + float(shift[0]), tr["exif_lon_deg"] + float(shift[1])))
    return out
