"""The simulated flight controller: MAVLink dispatch, parameters, commands, streams.

:class:`Autopilot` is sans-I/O. The link layer calls :meth:`Autopilot.handle`
for each received message (with the channel it came from) and
:meth:`Autopilot.step` with simulated time; whatever the autopilot wants to
send is collected in :attr:`Autopilot.outbox` as ``(channel | None, message)``
pairs (``None`` = every channel), which the link layer packs and writes.

Per-link state (:class:`~sitl.autopilot.channel.Channel`), message streams and the parameter
protocol live in :mod:`sitl.autopilot.channel` (:class:`~sitl.autopilot.channel.ChannelServices`,
which :class:`Autopilot` inherits); their names are re-exported here.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import commands, modes
from sitl.autopilot.channel import (
    HEARTBEAT_INTERVAL_S,  # noqa: F401 - public, re-exported
    PARAMS_PER_STEP,  # noqa: F401 - public, re-exported
    SEV_INFO,  # noqa: F401 - public, re-exported
    SEV_WARNING,  # noqa: F401 - public, re-exported
    VERSION_TEXT,  # noqa: F401 - public, re-exported
    Channel,
    ChannelServices,
)
from sitl.autopilot.mission import (
    FENCE,
    MAX_FENCE_ITEMS,
    MAX_RALLY_ITEMS,
    MISSION,
    RALLY,
    Item,
    ItemProtocol,
    ItemStore,
    WaypointStore,
    item_from_msg,
)
from sitl.autopilot.params import ParamTable
from sitl.autopilot.telemetry import Telemetry
from sitl.autopilot.trigger import Shot, TriggerCamera
from sitl.autopilot.vehicle import VehicleSim

logger = logging.getLogger(__name__)


@dataclasses.dataclass
class CameraEvent:
    """A picture taken: what CAMERA_FEEDBACK reports and the true pose for the renderer."""

    img_idx: int
    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


class Autopilot(ChannelServices):
    """Simulated ArduPilot flight controller (copter or rover).

    Parameters
    ----------
    kind : str
        ``"copter"`` or ``"rover"``.
    params : ParamTable
        Parameters (kept across reboots by the caller).
    home : tuple
        ``(lat_deg, lon_deg, alt_m, heading_deg)``.
    seed : int
        Seed of every random choice (attitude wobble, GPS noise).
    n_channels : int
        Number of links (channels 0..n-1).
    epoch_unix_s : float
        Simulated UNIX time at simulated time 0 (GPS time base).
    on_camera : callable, optional
        Called with a :class:`CameraEvent` for each picture.
    gps_warmup_s, ekf_gps_s : float
        Boot: seconds to the GPS fix, and of good GPS EKF3 waits for (:mod:`sitl.autopilot.prearm`).
    init_s : float, optional
        Length of the start-up (``init_ardupilot``); drawn (2-3.5 s) when None.
    """

    def __init__(self, kind: str, params: ParamTable, home: tuple[float, float, float, float], *,
                 seed: int = 0, n_channels: int = 4, epoch_unix_s: float = 1767225600.0,
                 on_camera: Callable[[CameraEvent], None] | None = None,
                 gps_warmup_s: float = 4.0, ekf_gps_s: float = 10.0,
                 init_s: float | None = None) -> None:
        self.kind = kind
        self.params = params
        self.now = 0.0
        self.epoch_unix_s = epoch_unix_s
        self.on_camera = on_camera
        self.outbox: list[tuple[int | None, Any]] = []
        self._deferred: list[tuple[int | None, Any]] = []
        self.fault_drop_pct = 0.0
        self.reboot_requested = False
        self.rng = np.random.default_rng(seed)
        self.sim = VehicleSim(kind, params, home, self.rng, self, gps_warmup_s=gps_warmup_s,
                              ekf_gps_s=ekf_gps_s, init_s=init_s)
        self.store = WaypointStore(self._home_item, self._can_clear)
        self.sim.store = self.store
        self.store.ready = lambda: self.sim.ekf.storage_ready(self.sim.time_boot_s)
        self.fence = ItemStore(FENCE, MAX_FENCE_ITEMS)
        self.rally = ItemStore(RALLY, MAX_RALLY_ITEMS)
        self.telemetry = Telemetry(self)
        self.channels = [Channel(i, params) for i in range(n_channels)]
        self.protocols = {
            MISSION: ItemProtocol(self.store, lambda: self.sysid, self.send, self.send_text_chan,
                                  on_complete=self._mission_uploaded),
            FENCE: ItemProtocol(self.fence, lambda: self.sysid, self.send, self.send_text_chan,
                                buffered=True, on_complete=self._fence_uploaded),
            RALLY: ItemProtocol(self.rally, lambda: self.sysid, self.send, self.send_text_chan,
                                on_complete=self._rally_uploaded),
        }
        self._last_change = self.store.change_count
        self.boot(0.0)

    # ------------------------------------------------------------------ boot
    def boot(self, now: float) -> None:
        """(Re)boot: apply boot-time parameters (SYSID_THISMAV, CAM1_TYPE)."""
        self.now = now
        self.sysid = int(self.params.get("SYSID_THISMAV"))
        self.params.set_internal("STAT_BOOTCNT", self.params.get("STAT_BOOTCNT") + 1)
        self.params.apply_visibility()
        self.camera = TriggerCamera(self.params, present=self.params.get("CAM1_TYPE") != 0)
        self.sim.reset_boot(now)
        for proto in self.protocols.values():
            proto.drop_link()
        for ch in self.channels:
            ch.init_intervals()
            ch.param_queue.clear()
        self.reboot_requested = False
        self._update_mis_total()

    # ------------------------------------------------------------------ outputs
    def send(self, chan: int | None, msg: Any) -> None:
        """Queue ``msg`` for channel ``chan`` (``None`` = all channels)."""
        self.outbox.append((chan, msg))

    def send_text_chan(self, severity: int, text: str, chan: int | None) -> None:
        """Send a STATUSTEXT (50 chars max) in the order it is made, as ArduPilot does: its
        ``GCS::send_textv`` services the statustext queue at once from the main thread, so a
        command's "Arm: ..." texts go out before its COMMAND_ACK (sent when the handler
        returns) and "Flight plan received" before the final MISSION_ACK."""
        self.outbox.append((chan, mavlink.MAVLink_statustext_message(severity, text[:50].encode())))
        logger.info("STATUSTEXT %s", text)

    def send_deferred(self, chan: int | None, msg: Any) -> None:
        """Queue a message as ArduPilot's ``send_message(MSG_...)`` does: after direct replies."""
        self._deferred.append((chan, msg))

    def drain(self) -> list[tuple[int | None, Any]]:
        """Return and clear everything queued for sending (direct messages and texts, then
        the deferred ``send_message(MSG_...)`` ones)."""
        out = self.outbox + self._deferred
        self.outbox, self._deferred = [], []
        return out

    # Hooks for VehicleSim -------------------------------------------------
    def text(self, severity: int, text: str) -> None:
        """STATUSTEXT to all links."""
        self.send_text_chan(severity, text, None)

    def mission_item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED to all links."""
        self.send_deferred(None, mavlink.MAVLink_mission_item_reached_message(seq))

    def mission_current_changed(self) -> None:
        """MISSION_CURRENT to all links."""
        self.send_deferred(None, self.telemetry.mission_current())

    def home_changed(self) -> None:
        """HOME_POSITION to all links."""
        msg = self.telemetry.home_position()
        if msg is not None:
            self.send_deferred(None, msg)

    def run_do_command(self, item: Item) -> None:
        """Mission DO commands handled outside the vehicle model (camera)."""
        if item.command == 206:
            self._camera_trigg_dist(item.param1, item.param3)
        elif item.command == 203 and item.x == 1:  # DO_DIGICAM_CONTROL, param5 (x) = shoot
            self._picture()
        elif item.command == 2000 and int(item.param3) == 1:
            self._picture()

    # ------------------------------------------------------------------ mission helpers
    def _home_item(self) -> Item:
        h = self.sim.home
        return Item(16, 0, 0.0, 0.0, 0.0, 0.0, int(round(h[0] * 1e7)), int(round(h[1] * 1e7)),
                    round(h[2] * 100) / 100)

    def _can_clear(self) -> bool:
        return not (self.sim.mission_running() and self.sim.armed)

    def _update_mis_total(self) -> None:
        self.params.set_internal("MIS_TOTAL", self.store.count())
        self.params.set_internal("FENCE_TOTAL", min(127, self.fence.count()))
        self.params.set_internal("RALLY_TOTAL", min(127, self.rally.count()))

    def _mission_uploaded(self) -> None:
        self._update_mis_total()
        self.mission_current_changed()

    def _fence_uploaded(self) -> None:
        self._update_mis_total()

    def _rally_uploaded(self) -> None:
        self._update_mis_total()

    # ------------------------------------------------------------------ camera
    def _camera_trigg_dist(self, distance: float, trigger_now: float) -> None:
        self.camera.set_trigger_distance(distance)
        if int(trigger_now) == 1:
            self._picture()

    def _picture(self) -> None:
        lat, lon, _ = self.sim.reported_location()
        shot = self.camera.take_picture(self.sim.time_boot_s, (lat, lon))
        if shot is not None:
            self._feedback(shot)

    def _feedback(self, shot: Shot) -> None:
        s = self.sim
        lat, lon, alt = s.reported_location()
        b = s.body
        tl, tn, ta = s.location()
        ev = CameraEvent(shot.img_idx, self.telemetry.gps_time_usec(), tl, tn, ta, ta - s.home[2],
                         b.roll_deg, b.pitch_deg, b.yaw_deg % 360.0)
        self.send_deferred(None, mavlink.MAVLink_camera_feedback_message(
            ev.time_usec, 0, 0, shot.img_idx, int(round(lat * 1e7)), int(round(lon * 1e7)),
            alt, s.rel_alt_m(), b.roll_deg, b.pitch_deg, b.yaw_deg % 360.0, 0.0, 0, shot.img_idx))
        if self.on_camera is not None:
            self.on_camera(ev)

    # ------------------------------------------------------------------ step
    def step(self, now: float, dt: float) -> None:
        """Advance simulated time to ``now`` (one physics step of ``dt``)."""
        self.now = now
        self.sim.step(now, dt)
        s = self.sim
        if self.camera.present:
            lat, lon, _ = s.reported_location()
            auto = (s.kind == modes.COPTER and s.mode == 3) or (s.kind == modes.ROVER and s.mode == 10)
            shot = self.camera.update(s.time_boot_s, gps_fix=s.gps_fix, mode_is_auto=auto,
                                      roll_deg=s.body.roll_deg,
                                      lat_lon=(lat, lon) if s.home_set else None)
            if shot is not None:
                self._feedback(shot)
        for proto in self.protocols.values():
            proto.update(s.time_boot_s)
        if self.store.change_count != self._last_change:
            self._last_change = self.store.change_count
            self._update_mis_total()
            self.sim.mission_changed()
        self._streams()

    # ------------------------------------------------------------------ dispatch
    def handle(self, msg: Any, chan: int) -> None:
        """Process one received MAVLink message from channel ``chan``."""
        mtype = msg.get_type()
        if logger.isEnabledFor(logging.DEBUG):
            logger.debug("rx chan %d %s", chan, msg)
        if mtype == "BAD_DATA" or msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == 1:
            return
        tgt_sys = getattr(msg, "target_system", 0)
        if tgt_sys not in (0, self.sysid):
            return
        tgt_comp = getattr(msg, "target_component", 0)
        if tgt_comp not in (0, 1) and mtype not in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return
        handler = self._handlers().get(mtype)
        if handler is not None:
            handler(msg, chan)

    def _handlers(self) -> dict[str, Callable[[Any, int], None]]:
        return {
            "PARAM_REQUEST_LIST": self._param_request_list,
            "PARAM_REQUEST_READ": self._param_request_read,
            "PARAM_SET": self._param_set,
            "COMMAND_LONG": lambda m, c: commands.handle_command_long(self, m, c),
            "COMMAND_INT": lambda m, c: commands.handle_command_int(self, m, c),
            "SET_MODE": lambda m, c: commands.handle_set_mode(self, m, c),
            "REQUEST_DATA_STREAM": self._request_data_stream,
            "MISSION_COUNT": lambda m, c: self._proto(m).handle_count(m, c, self.sim.time_boot_s),
            "MISSION_ITEM_INT": self._mission_item,
            "MISSION_ITEM": self._mission_item,
            "MISSION_REQUEST_LIST": lambda m, c: self._proto(m).handle_request_list(m, c),
            "MISSION_REQUEST_INT": self._mission_request,
            "MISSION_REQUEST": self._mission_request,
            "MISSION_WRITE_PARTIAL_LIST": lambda m, c: self._proto(m).handle_write_partial(
                m, c, self.sim.time_boot_s),
            "MISSION_CLEAR_ALL": lambda m, c: self._proto(m).handle_clear_all(m, c),
            "MISSION_SET_CURRENT": self._mission_set_current,
            "SET_POSITION_TARGET_GLOBAL_INT": lambda m, c: commands.handle_position_target(self, m),
            "RC_CHANNELS_OVERRIDE": self._rc_override,
        }

    def _proto(self, msg: Any) -> ItemProtocol:
        mtype = int(getattr(msg, "mission_type", 0))
        proto = self.protocols.get(mtype)
        if proto is None:
            return _UnsupportedProto(self, mtype)  # type: ignore[return-value]
        return proto

    def _mission_item(self, msg: Any, chan: int) -> None:
        current = int(msg.current)
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype == MISSION and current in (2, 3):
            self._guided_item(msg, chan, current)
            return
        self._proto(msg).handle_item(msg, chan, self.sim.time_boot_s)

    def _guided_item(self, msg: Any, chan: int, current: int) -> None:
        item, result = item_from_msg(msg)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if item is not None:
            if current == 2:
                ok = self.sim.guided_goto(item.lat_deg, item.lon_deg, item.z, item.frame)
                result = 0 if ok else 1
            else:
                result = 0
                if self.sim.guided_target is not None and self.sim.target is not None:
                    alt = item.z if item.frame in (0, 5) else self.sim.home[2] + item.z
                    g = self.sim.guided_target
                    self.sim.guided_target = self.sim.target = (g[0], g[1], alt)
        self.send(chan, mavlink.MAVLink_mission_ack_message(src[0], src[1], result, MISSION))

    def _mission_request(self, msg: Any, chan: int) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        cur = self.sim.nav_index if mtype == MISSION else None
        self._proto(msg).handle_request(msg, chan, cur)

    def _mission_set_current(self, msg: Any, chan: int) -> None:
        if self.sim.set_current(int(msg.seq)):
            total = max(0, self.store.count() - 1)
            self.send(chan, mavlink.MAVLink_mission_current_message(int(msg.seq), total,
                                                                    int(self.sim.mis_state), 0))

    def _rc_override(self, msg: Any, chan: int) -> None:
        if msg.get_srcSystem() != int(self.params.get("SYSID_MYGCS")):
            return
        thr = int(msg.chan3_raw)
        if thr not in (0, 65535, 65534):
            self.sim.throttle_up = thr > 1100


class _UnsupportedProto:
    """Answers every mission-protocol message of an unknown mission_type with UNSUPPORTED."""

    def __init__(self, ap: Autopilot, mtype: int) -> None:
        self.ap, self.mtype = ap, mtype

    def _nack(self, msg: Any, chan: int, *_: Any) -> None:
        self.ap.send(chan, mavlink.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), 3, self.mtype))

    handle_count = handle_request_list = handle_write_partial = handle_item = _nack
    handle_request = handle_clear_all = _nack
