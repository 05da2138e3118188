"""Run a simulated vehicle: real-time x speedup main loop, links, reboot, shutdown.

The simulation advances in fixed steps of :data:`DT_S` simulated seconds
(ArduPilot's camera and mission code run at 50 Hz or faster). The loop wakes
every :data:`TICK_S` wall seconds, runs the steps due by then and flushes the
outbox; received messages are handled as soon as they arrive.

Like ArduPilot SITL (SERIAL0 is ``"tcp:0:wait"``: ``UARTDriver`` blocks in ``accept`` before
the vehicle's ``setup``), the vehicle does not start until a client connects to SERIAL0,
and again after a reboot: simulated time stands still and nothing is answered until then
(``--no-wait`` starts at once, as ``--serial0 tcp:0`` does).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import signal
from typing import Any

from sitl.autopilot.autopilot import Autopilot
from sitl.autopilot.faults import FaultParams
from sitl.autopilot.links import Links
from sitl.autopilot.params import ParamTable
from sitl.autopilot.signing import Signing, load_key_file, storage_for_key
from sitl.ports import tcp_ports

logger = logging.getLogger(__name__)

DT_S = 0.02
TICK_S = 0.01
MAX_STEPS_PER_TICK = 500
REBOOT_WALL_S = 1.0
CMAC = (-35.363261, 149.165230, 584.0, 353.0)


@dataclasses.dataclass(frozen=True)
class SitlConfig:
    """Everything ``python -m sitl`` takes on the command line."""

    kind: str
    instance: int = 0
    home: tuple[float, float, float, float] = CMAC
    speedup: float = 1.0
    defaults: tuple[str, ...] = ()
    sysid: int | None = None
    seed: int = 0
    faults: FaultParams = FaultParams()
    udp_out: tuple[tuple[str, int], ...] = ()
    world_dir: str | None = None
    images_dir: str | None = None
    gps_warmup_s: float = 4.0
    ekf_gps_s: float = 10.0
    init_s: float | None = None
    gps_noise_m: float | None = None
    wind: tuple[float, float] | None = None
    bind_host: str = "0.0.0.0"
    signing_key_file: str | None = None
    wait_serial0: bool = True

    @property
    def tcp_ports(self) -> list[int]:
        """SERIAL0/1/2 ports: 5760, 5762, 5763 + 10*instance."""
        return list(tcp_ports(self.instance))


def build_params(cfg: SitlConfig) -> ParamTable:
    """Parameter table with ``--defaults`` files and command-line overrides applied."""
    params = ParamTable(cfg.kind)
    params.load_defaults(cfg.defaults)
    if cfg.sysid is not None:
        params.set_internal("SYSID_THISMAV", cfg.sysid)
    params.set_internal("SIM_SPEEDUP", cfg.speedup)
    if cfg.gps_noise_m is not None:
        params.set_internal("SIM_GPS_NOISE", cfg.gps_noise_m)
    if cfg.wind is not None:
        params.set_internal("SIM_WIND_SPD", cfg.wind[0])
        params.set_internal("SIM_WIND_DIR", cfg.wind[1])
    params.apply_visibility()
    return params


class Runner:
    """Owns the autopilot, its links and the clock."""

    def __init__(self, cfg: SitlConfig, params: ParamTable, on_camera: Any = None) -> None:
        self.cfg = cfg
        key = load_key_file(cfg.signing_key_file) if cfg.signing_key_file else None
        self.signing = Signing(storage_for_key(key))
        self.links = Links(cfg.tcp_ports, list(cfg.udp_out), cfg.faults, cfg.seed, self._deliver,
                           self._links_changed, cfg.bind_host, signing=self.signing)
        self.links.wait_serial0 = cfg.wait_serial0
        self.ap = Autopilot(cfg.kind, params, cfg.home, seed=cfg.seed,
                            n_channels=len(self.links.channels), on_camera=on_camera,
                            gps_warmup_s=cfg.gps_warmup_s, ekf_gps_s=cfg.ekf_gps_s,
                            init_s=cfg.init_s)
        if cfg.kind == "rover" and cfg.world_dir:
            from sitl.autopilot.rover.world import ObstacleMap

            self.ap.sim.obstacles = ObstacleMap.load(cfg.world_dir, cfg.home[0], cfg.home[1])
        self.sim_now = 0.0
        self._stop = asyncio.Event()
        self._anchor_wall = 0.0
        self._anchor_sim = 0.0
        self._speedup = cfg.speedup
        self.waiting = cfg.wait_serial0

    # ------------------------------------------------------------------ I/O glue
    def _deliver(self, msg: Any, chan: int) -> None:
        if self.waiting:
            return  # ArduPilot is still blocked in SERIAL0's accept: nothing runs
        if msg.get_type() == "SETUP_SIGNING":
            if msg.target_system in (0, self.ap.sysid):
                self.signing.setup(msg)
            return
        try:
            self.ap.handle(msg, chan)
        except Exception:  # noqa: BLE001 - bad input must never crash the vehicle
            logger.exception("error handling %s", msg.get_type())
        self._flush()

    def _links_changed(self) -> None:
        for ch in self.links.channels:
            self.ap.set_channel_active(ch.index, ch.active)
        if self.waiting and self.links.channels[0].writers:
            self.waiting = False  # the boot starts now (simulated time resumes from here)
            self._reanchor(asyncio.get_running_loop())

    def _flush(self) -> None:
        for chan, msg in self.ap.drain():
            self.links.send(chan, msg, self.ap.sysid)
        if self.cfg.faults.active:
            drops = [c.in_faults.drop_fraction for c in self.links.channels if c.in_faults.frames]
            self.ap.fault_drop_pct = max(drops) if drops else 0.0

    # ------------------------------------------------------------------ clock
    def _reanchor(self, loop: asyncio.AbstractEventLoop) -> None:
        self._anchor_wall = loop.time()
        self._anchor_sim = self.sim_now

    def _advance(self, loop: asyncio.AbstractEventLoop) -> None:
        speedup = max(0.01, self.ap.params.get("SIM_SPEEDUP"))
        if speedup != self._speedup:
            self._speedup = speedup
            self._reanchor(loop)
        target = self._anchor_sim + (loop.time() - self._anchor_wall) * speedup
        steps = 0
        while self.sim_now + DT_S <= target + 1e-9:
            self.sim_now += DT_S
            self.ap.step(self.sim_now, DT_S)
            self._signing_tick()
            self._flush()  # per step: keeps event and streamed messages in time order
            steps += 1
            if steps >= MAX_STEPS_PER_TICK:
                self._reanchor(loop)  # cannot keep up: slow down instead of bursting
                break

    def _signing_tick(self) -> None:
        gps = self.ap.sim.gps_fix >= 3
        self.signing.tick(self.sim_now, self.ap.epoch_unix_s + self.ap.now if gps else None)

    async def _reboot(self) -> None:
        logger.info("rebooting")
        self._flush()
        await asyncio.sleep(0.05)
        await self.links.stop()
        self.signing.save()
        await asyncio.sleep(REBOOT_WALL_S)
        self.ap.boot(self.sim_now)
        self.signing.load()
        self.waiting = self.cfg.wait_serial0
        await self.links.start()
        self._reanchor(asyncio.get_running_loop())

    async def run(self) -> None:
        """Serve until :meth:`stop` (or SIGINT/SIGTERM in :func:`run_sitl`)."""
        loop = asyncio.get_running_loop()
        await self.links.start()
        logger.info("%s sysid %d serving on tcp ports %s", self.cfg.kind, self.ap.sysid,
                    self.cfg.tcp_ports)
        self._reanchor(loop)
        try:
            while not self._stop.is_set():
                if not self.waiting:
                    self._advance(loop)
                self._flush()
                if self.ap.reboot_requested:
                    await self._reboot()
                try:
                    await asyncio.wait_for(self._stop.wait(), TICK_S)
                except asyncio.TimeoutError:
                    pass
        finally:
            await self.links.stop()

    def stop(self) -> None:
        """Ask the main loop to end."""
        self._stop.set()


async def _amain(cfg: SitlConfig, params: ParamTable) -> int:
    sink = None
    if cfg.world_dir and cfg.images_dir:
        from sitl.camera.capture import CaptureSink

        sink = CaptureSink(cfg.world_dir, cfg.images_dir, cfg.seed)
    runner = Runner(cfg, params, on_camera=sink)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, runner.stop)
    try:
        await runner.run()
    finally:
        if sink is not None:
            await asyncio.to_thread(sink.close)
    return 0


def run_sitl(cfg: SitlConfig) -> int:
    """Run a vehicle until SIGINT/SIGTERM; returns the process exit code."""
    params = build_params(cfg)
    return asyncio.run(_amain(cfg, params))
