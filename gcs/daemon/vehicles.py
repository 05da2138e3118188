"""The vehicle link tasks: connect, publish telemetry and link health, reconnect."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time

from gcs.daemon.types import finite_lonlat
from gcs.store import VehicleStatus

logger = logging.getLogger(__name__)


class VehicleTasks:
    """Mixin of :class:`gcs.daemon.core.Daemon`: the vehicle link tasks: connect, publish telemetry and link health, reconnect."""

    async def _vehicle_task(self, role: str, url: str) -> None:
        from autopilot_bridge import BridgeError, connect
        from autopilot_bridge.signing import SigningKeyError, load_key_file

        s = self.settings
        while not self._stop.is_set():
            try:
                key = await asyncio.to_thread(load_key_file, s.signing_key_file) if s.signing_key_file else None
                async with await connect(url, sysid=s.gcs_sysid, compid=s.gcs_compid,
                                         connect_timeout_s=s.connect_timeout_s, signing_key=key) as link:
                    vehicle = await self._wait_role(link, role)
                    self._vehicles[role] = vehicle
                    self._vehicle_ready[role].set()
                    self.store.note(f"{role} connected: sysid {vehicle.sysid} on {url}")
                    with contextlib.suppress(BridgeError, TimeoutError):
                        await vehicle.request_telemetry(4.0)
                    feedback = None
                    watch = asyncio.create_task(self._watch_vehicle(role, vehicle))  # verify mission, reboots
                    if role == "copter" and hasattr(self.stages, "add_camera_feedback"):
                        feedback = asyncio.create_task(self._camera_feedback(vehicle))
                    try:
                        await self._publish_telemetry(role, url, vehicle, link)
                    finally:
                        watch.cancel()
                        if feedback is not None:
                            feedback.cancel()
                            with contextlib.suppress(asyncio.CancelledError, Exception):
                                await feedback
            except (BridgeError, OSError, TimeoutError, SigningKeyError) as exc:
                self.store.set_vehicle(VehicleStatus(name=role, kind=role, url=url, connected=False,
                                                     error=f"{type(exc).__name__}: {exc}"))
            finally:
                self._vehicles.pop(role, None)
                self._vehicle_ready[role].clear()
            if await self._sleep(s.retry_delay_s):
                return

    async def _camera_feedback(self, copter) -> None:
        """Hand every CAMERA_FEEDBACK to the imagery stage (images are matched by img_idx)."""
        async for msg in copter.messages("CAMERA_FEEDBACK"):
            try:
                self.stages.add_camera_feedback(msg)
            except Exception as exc:  # noqa: BLE001 - a bad event must not end the stream
                logger.warning("CAMERA_FEEDBACK ignored: %s", exc)
                continue
            self._last_feedback_at = time.monotonic()
            p = self.store.snapshot.pipeline
            self.store.update_pipeline(camera_feedback=p.camera_feedback + 1)

    async def _wait_role(self, link, role: str):
        from autopilot_bridge import LinkTimeout

        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.settings.connect_timeout_s
        while True:
            for v in list(getattr(link, "vehicles", {}).values()):
                if v.kind == role:
                    return v
            left = deadline - loop.time()
            if left <= 0:
                dropped = link.dropped_frames_note(every_s=0.0) if hasattr(link, "dropped_frames_note") else None
                raise LinkTimeout(f"no {role} HEARTBEAT on {link.name} in {self.settings.connect_timeout_s:.0f} s"
                                  + (f"; {dropped}" if dropped else ""))
            with contextlib.suppress(Exception):
                await link.wait_vehicle(timeout=min(left, 0.5))
            await asyncio.sleep(0.05)

    async def _publish_telemetry(self, role: str, url: str, vehicle, link) -> None:
        from autopilot_bridge import LinkClosed

        lost_at: float | None = None
        verify: asyncio.Task | None = None
        try:
            while not self._stop.is_set():
                if getattr(link, "closed", False):
                    raise LinkClosed(f"{url} closed")
                status = VehicleStatus.from_state(role, vehicle.state, url=url)
                self.store.set_vehicle(status)
                lost_at, regained = self._link_health(role, status, lost_at)
                if regained:  # the transport reconnects by itself: resynchronise as on a new connection
                    verify = asyncio.create_task(self._verify_mission(role, vehicle, "link regained"))
                if dropped := link.dropped_frames_note(every_s=60.0):
                    self.store.note(f"{role} link {url}: {dropped}")
                if role == "copter":
                    self._check_survey_done(status)
                await self._sleep(self.settings.telemetry_interval_s)
        finally:
            if verify is not None:
                verify.cancel()

    def _link_health(self, role: str, status: VehicleStatus, lost_at: float | None) -> tuple[float | None, bool]:
        """Tell the operator when a vehicle's HEARTBEATs stop and when they come back.

        Returns the monotonic time the link was lost (None while it is up) and whether it came back now.
        """
        age = status.last_heartbeat_age_s
        if not status.connected:
            if lost_at is None and age is not None:  # None: no HEARTBEAT yet on this connection
                self._error(f"{role} link lost: no HEARTBEAT for {age:.0f} s")
                return time.monotonic() - age, False
            return lost_at, False
        if lost_at is not None:
            self.store.note(f"{role} link regained after {time.monotonic() - lost_at:.0f} s without HEARTBEAT: "
                            f"re-verifying its mission")
            return None, True
        return None, False

    def _vehicle_status(self, role: str) -> VehicleStatus | None:
        return self.store.snapshot.vehicles.get(role)

    def _rover_lonlat(self) -> tuple[float, float] | None:
        return finite_lonlat(self._vehicle_status("rover")) or self.settings.rover_start_lonlat

    async def _wait_vehicle(self, role: str):
        stop = asyncio.ensure_future(self._stop.wait())
        ready = asyncio.ensure_future(self._vehicle_ready[role].wait())
        await asyncio.wait({stop, ready}, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        ready.cancel()
        return self._vehicles.get(role)

    async def _wait_position(self, role: str, timeout_s: float = 10.0) -> VehicleStatus | None:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end and not self._stop.is_set():
            st = self._vehicle_status(role)
            if finite_lonlat(st) is not None:
                return st
            await self._sleep(0.1)
        return self._vehicle_status(role)
