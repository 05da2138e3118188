"""Parameter table with ArduPilot names, types and defaults, and ``--defaults`` files.

Only the parameters the simulated behaviour uses are present (ArduPilot has
over a thousand). Names and units follow ArduPilot 4.5 (``WPNAV_SPEED`` in
cm/s, ``RTL_ALT`` in cm, ``CAMn_*`` multi-instance camera parameters,
``SRn_*`` stream rates per serial port).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
from collections.abc import Iterable, Iterator

logger = logging.getLogger(__name__)

INT8, INT16, INT32, REAL32 = 2, 4, 6, 9  # MAV_PARAM_TYPE

STREAM_PARAM_SUFFIXES = (
    "RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3",
    "PARAMS", "ADSB",
)
N_SERIAL_PORTS = 4  # SERIAL0..3: TCP 5760, 5762, 5763 and the optional --out link

CAMERA_SUB = (
    ("TRIGG_DIST", 0.0, REAL32), ("DURATION", 10, INT8), ("SERVO_ON", 1300, INT16),
    ("SERVO_OFF", 1100, INT16), ("RELAY_ON", 1, INT8), ("INTRVAL_MIN", 0.0, REAL32),
    ("FEEDBAK_PIN", -1, INT8), ("FEEDBAK_POL", 1, INT8), ("OPTIONS", 0, INT16),
    ("MNT_INST", 0, INT8), ("HFOV", 0.0, REAL32), ("VFOV", 0.0, REAL32),
)

_COMMON: tuple[tuple[str, float, int], ...] = (
    ("SYSID_THISMAV", 1, INT16), ("SYSID_MYGCS", 255, INT16), ("SYSID_ENFORCE", 0, INT8),
    ("FORMAT_VERSION", 120, INT16), ("ARMING_CHECK", 1, INT32), ("ARMING_REQUIRE", 1, INT8),
    ("CAM1_TYPE", 0, INT8), ("CAM2_TYPE", 0, INT8), ("CAM_AUTO_ONLY", 0, INT8),
    ("CAM_MAX_ROLL", 0, INT16), ("GPS_TYPE", 1, INT8), ("GPS_AUTO_CONFIG", 1, INT8),
    ("BATT_MONITOR", 4, INT8), ("BATT_CAPACITY", 3300, INT32), ("FS_GCS_ENABLE", 0, INT8),
    ("FENCE_ENABLE", 0, INT8), ("FENCE_TOTAL", 0, INT8), ("RALLY_TOTAL", 0, INT8),
    ("MIS_TOTAL", 0, INT16), ("MIS_RESTART", 0, INT8), ("MIS_OPTIONS", 0, INT16),
    ("LOG_BITMASK", 176126, INT32), ("STAT_BOOTCNT", 0, INT16),
    ("SIM_SPEEDUP", 1.0, REAL32), ("SIM_WIND_SPD", 0.0, REAL32), ("SIM_WIND_DIR", 180.0, REAL32),
    ("SIM_GPS_NOISE", 0.0, REAL32), ("SIM_GPS_DISABLE", 0, INT8),
)

_COPTER: tuple[tuple[str, float, int], ...] = (
    ("FRAME_CLASS", 1, INT8), ("FRAME_TYPE", 1, INT8), ("WPNAV_SPEED", 1000.0, REAL32),
    ("WPNAV_RADIUS", 200.0, REAL32), ("WPNAV_SPEED_UP", 250.0, REAL32),
    ("WPNAV_SPEED_DN", 150.0, REAL32), ("WPNAV_ACCEL", 250.0, REAL32),
    ("WPNAV_ACCEL_Z", 100.0, REAL32), ("WP_YAW_BEHAVIOR", 2, INT8), ("LAND_SPEED", 50, INT16),
    ("LAND_SPEED_HIGH", 0, INT16), ("LAND_ALT_LOW", 1000, INT16), ("RTL_ALT", 1500, INT32),
    ("RTL_ALT_FINAL", 0, INT16), ("RTL_SPEED", 0, INT16), ("RTL_LOIT_TIME", 5000, INT32),
    ("RTL_CLIMB_MIN", 0, INT16), ("DISARM_DELAY", 10, INT8), ("AUTO_OPTIONS", 0, INT32),
    ("PILOT_TKOFF_ALT", 0.0, REAL32), ("PILOT_SPEED_UP", 250, INT16), ("ANGLE_MAX", 3000, INT16),
    ("ATC_RATE_Y_MAX", 0.0, REAL32), ("FLTMODE1", 7, INT8), ("INITIAL_MODE", 0, INT8), ("SERVO1_FUNCTION", 33, INT16),
    ("SERVO2_FUNCTION", 34, INT16), ("SERVO3_FUNCTION", 35, INT16), ("SERVO4_FUNCTION", 36, INT16),
)

# Rover defaults: ArduPilot 4.5 (AR_WPNav WP_SPEED 2, AR_PivotTurn WP_PIVOT_*), with the values
# Tools/autotest/default_params/rover.parm sets for SITL (CRUISE_SPEED 5, CRUISE_THROTTLE 30,
# WP_RADIUS 3). WP_OVERSHOOT is kept for GCSs that read it; AR_WPNav no longer uses it.
_ROVER: tuple[tuple[str, float, int], ...] = (
    ("FRAME_CLASS", 1, INT8), ("WP_SPEED", 2.0, REAL32), ("CRUISE_SPEED", 5.0, REAL32),
    ("CRUISE_THROTTLE", 30, INT8), ("WP_RADIUS", 3.0, REAL32), ("WP_OVERSHOOT", 2.0, REAL32),
    ("WP_PIVOT_ANGLE", 60, INT16), ("WP_PIVOT_RATE", 60, INT16), ("WP_PIVOT_DELAY", 0.0, REAL32),
    ("WP_ACCEL", 0.0, REAL32), ("WP_JERK", 0.0, REAL32), ("TURN_RADIUS", 0.9, REAL32),
    ("ATC_ACCEL_MAX", 1.0, REAL32), ("ATC_DECEL_MAX", 0.0, REAL32), ("ATC_STR_ACC_MAX", 120.0, REAL32),
    ("ATC_STR_ANG_P", 2.0, REAL32), ("FS_CRASH_CHECK", 0, INT8),
    ("ATC_STR_RAT_MAX", 120.0, REAL32), ("ATC_TURN_MAX_G", 0.6, REAL32), ("RTL_SPEED", 0.0, REAL32),
    ("INITIAL_MODE", 0, INT8), ("MODE1", 0, INT8), ("AUTO_KICKSTART", 0.0, REAL32),
    ("SERVO1_FUNCTION", 26, INT16), ("SERVO3_FUNCTION", 70, INT16), ("SERVO2_FUNCTION", 0, INT16),
    ("SERVO4_FUNCTION", 0, INT16),
)

_COPTER_SR, _ROVER_SR = 0, 1  # AP_MAV_DEFAULT_STREAM_RATE_* (GCS_MAVLink_Parameters.cpp)


class ParamFileError(ValueError):
    """A ``--defaults`` parameter file could not be read (carries path and line)."""

    def __init__(self, path: str, line: int, msg: str) -> None:
        super().__init__(f"{path}:{line}: {msg}")
        self.path, self.line, self.msg = path, line, msg


@dataclasses.dataclass
class Param:
    """One parameter: name, value (as stored), MAV_PARAM_TYPE and default."""

    name: str
    value: float
    ptype: int
    default: float
    hidden: bool = False
    read_only: bool = False


def _coerce(value: float, ptype: int) -> float:
    if ptype == REAL32:
        return float(value)
    bits = {INT8: 8, INT16: 16, INT32: 32}[ptype]
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return float(min(hi, max(lo, int(round(value)))))


class ParamTable:
    """ArduPilot-like parameter storage with stable indices.

    Parameters
    ----------
    kind : str
        ``"copter"`` or ``"rover"``; selects the vehicle parameters and
        default stream rates.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._params: dict[str, Param] = {}
        rows = list(_COMMON) + list(_COPTER if kind == "copter" else _ROVER)
        for n in range(5, 17):
            rows.append((f"SERVO{n}_FUNCTION", 0, INT16))
        sr = _COPTER_SR if kind == "copter" else _ROVER_SR
        for port in range(N_SERIAL_PORTS):
            for suffix in STREAM_PARAM_SUFFIXES:
                rate = 10 if (suffix == "PARAMS" and sr) else (0 if suffix == "ADSB" else sr)
                rows.append((f"SR{port}_{suffix}", rate, INT16))
        for inst in (1, 2):
            for suffix, default, ptype in CAMERA_SUB:
                rows.append((f"CAM{inst}_{suffix}", default, ptype))
        for name, default, ptype in sorted(rows, key=lambda r: r[0]):
            self._params[name] = Param(name, _coerce(default, ptype), ptype, _coerce(default, ptype))
        self._params["MIS_TOTAL"].read_only = True
        self._params["STAT_BOOTCNT"].read_only = True
        self.apply_visibility()

    def apply_visibility(self) -> None:
        """Hide ``CAMn_*`` sub-parameters while ``CAMn_TYPE`` is 0 (as at boot on ArduPilot)."""
        for inst in (1, 2):
            hidden = self.get(f"CAM{inst}_TYPE") == 0
            for suffix, _, _ in CAMERA_SUB:
                self._params[f"CAM{inst}_{suffix}"].hidden = hidden

    def visible(self) -> list[Param]:
        """Return the visible parameters in index order."""
        return [p for p in self._params.values() if not p.hidden]

    def __contains__(self, name: str) -> bool:
        p = self._params.get(name)
        return p is not None and not p.hidden

    def __iter__(self) -> Iterator[Param]:
        return iter(self.visible())

    def get(self, name: str) -> float:
        """Return a parameter's value (hidden ones too); ``KeyError`` if unknown."""
        return self._params[name].value

    def lookup(self, name: str) -> tuple[int, Param] | None:
        """Return ``(index, Param)`` of a visible parameter, or ``None``."""
        for i, p in enumerate(self.visible()):
            if p.name == name:
                return i, p
        return None

    def by_index(self, index: int) -> Param | None:
        """Return the visible parameter at ``index`` or ``None``."""
        vis = self.visible()
        return vis[index] if 0 <= index < len(vis) else None

    def set(self, name: str, value: float, *, force: bool = False) -> Param | None:
        """Set a visible parameter; returns it, or ``None`` if unknown/hidden/read-only/NaN."""
        p = self._params.get(name)
        if p is None or (p.hidden and not force) or (p.read_only and not force):
            return None
        if not math.isfinite(value):
            return None
        p.value = _coerce(value, p.ptype)
        return p

    def set_internal(self, name: str, value: float) -> None:
        """Set a parameter from vehicle code (read-only and hidden allowed)."""
        p = self._params[name]
        p.value = _coerce(value, p.ptype)

    def load_defaults(self, paths: Iterable[str]) -> list[str]:
        """Apply ArduPilot ``NAME VALUE`` files as new defaults; return unknown names.

        Raises
        ------
        ParamFileError
            If a file cannot be read or a line is malformed.
        """
        unknown: list[str] = []
        for path in paths:
            for name, value in read_param_file(path):
                p = self._params.get(name)
                if p is None:
                    unknown.append(name)
                    logger.warning("%s: unknown parameter %s ignored", path, name)
                    continue
                p.value = p.default = _coerce(value, p.ptype)
        self.apply_visibility()
        return unknown


def read_param_file(path: str) -> list[tuple[str, float]]:
    """Parse an ArduPilot parameter file (``NAME VALUE`` or ``NAME,VALUE``, ``#`` comments).

    Raises
    ------
    ParamFileError
        Unreadable file, or a line without a name and a numeric value.
    """
    try:
        text = pathlib.Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ParamFileError(path, 0, f"cannot read parameter file: {exc.strerror}") from exc
    out: list[tuple[str, float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").replace("\t", " ").split()
        if len(fields) < 2:
            raise ParamFileError(path, lineno, f"expected 'NAME VALUE', got {raw.strip()!r}")
        name, value_s = fields[0].upper(), fields[1]
        try:
            value = float(value_s)
        except ValueError:
            raise ParamFileError(path, lineno, f"value of {name} is not a number: {value_s!r}") from None
        if len(name) > 16:
            raise ParamFileError(path, lineno, f"parameter name longer than 16 characters: {name}")
        out.append((name, value))
    return out
