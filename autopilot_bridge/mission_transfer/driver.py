"""The async driver of the transfer machines, and the verified upload / download / clear calls.

:func:`run_machine` feeds a machine with the link's messages and the clock;
:func:`upload` always verifies by download (see :mod:`autopilot_bridge.mission_transfer`).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import time
from collections.abc import Callable, Sequence

from autopilot_bridge.channel import Channel
from autopilot_bridge.errors import MissionTransferError, MissionVerifyError
from autopilot_bridge.mission_transfer.boot_wait import NoSpace, capacity_of, no_space_verdict
from autopilot_bridge.mission_transfer.download_machine import ClearMachine, DownloadMachine
from autopilot_bridge.mission_transfer.machine import MISSION_MESSAGES, TransferParams, _Machine
from autopilot_bridge.mission_transfer.upload_machine import UploadMachine
from autopilot_bridge.mission_transfer.verify import _first_mismatch
from autopilot_bridge.readiness import OnWait, notify_wait
from autopilot_bridge.telemetry import statustext
from autopilot_bridge.types import MissionItem, MissionResult, MissionType

logger = logging.getLogger(__name__)


async def run_machine(link: Channel, machine: _Machine) -> None:
    """Drive a machine with the link's messages from its target and the wall clock.

    Raises the machine's error, if any.
    """
    clock = link.clock
    hint = getattr(link, "rtt_hint_s", None)    # RTT learned by earlier transfers on this link
    if hint is not None and machine.rtt.samples == 0:
        machine.rtt.srtt, machine.rtt.rttvar = hint, hint / 2
    async with link.subscribe(MISSION_MESSAGES, sysid=machine.ts, maxsize=5000) as sub:
        for m in machine.start(clock.monotonic()):  # type: ignore[attr-defined]
            await link.send(m)
        while not machine.done:
            wait_s = machine.deadline - clock.monotonic()
            msg = await sub.get(timeout=max(0.0, min(wait_s, 1.0)))
            out = machine.step(msg, clock.monotonic())
            if msg is not None:             # a burst of replies: process them all first
                while not machine.done and (nxt := sub.get_nowait()) is not None:
                    out += machine.step(nxt, clock.monotonic())
                out += machine.step(None, clock.monotonic())
            for m in out:
                await link.send(m)
    if machine.rtt.samples:
        link.rtt_hint_s = machine.rtt.srtt
    if machine.error is not None:
        raise machine.error


@dataclasses.dataclass(frozen=True, slots=True)
class UploadReport:
    """What an upload took.

    Attributes
    ----------
    count : int
        Items on the vehicle (verified).
    duration_s : float
        Upload + verify, wall time.
    upload_s, verify_s : float
        The two phases.
    attempts : int
        Whole upload attempts (a failed verify triggers one more).
    stats : dict
        Counters of the last upload machine (sent, retransmits, nacks, restarts).
    ack : MissionResult or None
        Final MISSION_ACK of the upload (``None`` if lost).
    boot_waits : int
        MISSION_COUNTs answered NO_SPACE while the vehicle was starting, and sent again.
    """

    count: int
    duration_s: float
    upload_s: float
    verify_s: float
    attempts: int
    stats: dict
    ack: MissionResult | None
    boot_waits: int = 0


def _count_refused_no_space(exc: MissionTransferError) -> bool:
    return exc.result == MissionResult.NO_SPACE and exc.phase == "count"


async def _capacity_said(sub, wait_s: float = 0.3) -> int | None:
    """N of the vehicle's "Only N items are supported" (it follows the NO_SPACE ACK)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + wait_s
    while (left := end - loop.time()) > 0:
        msg = await sub.get(timeout=left)
        if msg is None:
            break
        cap = capacity_of(statustext(msg))
        if cap is not None:
            return cap
    return None


async def _upload_through_boot(link: Channel, items: Sequence[MissionItem], make: Callable[[], UploadMachine],
                               params: TransferParams, booting: Callable[[], bool] | None,
                               on_wait: OnWait | None) -> tuple[UploadMachine, int]:
    """Run upload machines until one gets through, sending the MISSION_COUNT again while a
    NO_SPACE means the vehicle is still starting (:func:`no_space_verdict`).

    Returns the last machine (done, or ended with a maybe-lost final ACK) and the waits.
    """
    loop = asyncio.get_running_loop()
    first: float | None = None
    waits, delay, last_reason = 0, params.boot_retry_s, None
    while True:
        up = make()
        async with link.subscribe("STATUSTEXT", sysid=up.ts) as texts:
            try:
                await run_machine(link, up)
                return up, waits
            except MissionTransferError as exc:
                if up.maybe_complete:
                    return up, waits
                if not _count_refused_no_space(exc):
                    raise
                capacity = await _capacity_said(texts)
        now = loop.time()
        first = now if first is None else first
        ns = NoSpace(len(items), capacity, bool(booting and booting()), now - first, params.boot_wait_s)
        reason = no_space_verdict(ns)
        said = "" if capacity is None else f" (the vehicle: Only {capacity} items are supported)"
        if reason is None:
            raise MissionTransferError(MissionResult.NO_SPACE, "count", None,
                                       f"{len(items)} items refused{said}"
                                       + (f" for {ns.waited_s:.0f} s" if ns.waited_s else ""))
        waits += 1
        text = f"MISSION_COUNT {len(items)} answered NO_SPACE: {reason}"
        if text != last_reason:
            last_reason = text
            logger.info("upload: %s", text)
            await notify_wait(on_wait, text)
        await asyncio.sleep(delay)
        delay = min(4.0, delay * 2)


async def upload(link: Channel, target_system: int, items: Sequence[MissionItem], *,
                 target_component: int = 1, mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams(), verify: bool = True,  # noqa: B008 (frozen)
                 attempts: int = 2, ardupilot: bool = True,
                 booting: Callable[[], bool] | None = None,
                 on_wait: OnWait | None = None) -> UploadReport:
    """Upload ``items`` and verify them by download.

    Parameters
    ----------
    link : Channel
        An open link (:class:`~autopilot_bridge.link.MavLink`).
    target_system, target_component : int
        The vehicle.
    items : sequence of MissionItem
        Seq 0..n-1; for MISSION seq 0 is the home placeholder.
    mission_type : MissionType
        MISSION, FENCE or RALLY.
    params : TransferParams
        Timers.
    verify : bool
        Read the mission back and compare (default; only skip it for diagnostics).
    attempts : int
        Whole uploads to try when the read-back differs.
    ardupilot : bool
        The vehicle runs ArduPilot: accept a read-back that differs only as AP_Mission's
        storage changes items (:func:`ardupilot_item_matches`); otherwise compare exactly.
    booting : callable, optional
        Whether the vehicle's HEARTBEAT says it is starting; with "Only 0 items are
        supported" it makes a NO_SPACE answer a wait (``params.boot_wait_s``), not a failure.
    on_wait : callable, optional
        Told (sync or async) why the upload waits, whenever the reason changes.

    Returns
    -------
    UploadReport

    Raises
    ------
    MissionTransferError
        Rejected (``result`` = MAV_MISSION_RESULT, ``phase``, ``item_seq``); NO_SPACE only
        when the mission does not fit or the vehicle still refuses after ``boot_wait_s``.
    MissionTransferTimeout
        The vehicle stopped answering.
    MissionVerifyError
        The read-back differs after every attempt.
    """
    compare_home = int(mission_type) != MissionType.MISSION
    t0 = time.monotonic()
    last: MissionTransferError | None = None
    waits = 0
    for attempt in range(1, attempts + 1):
        up, w = await _upload_through_boot(
            link, items, lambda: UploadMachine(items, target_system=target_system,
                                               target_component=target_component,
                                               mission_type=mission_type, params=params),
            params, booting, on_wait)
        waits += w
        t_up = time.monotonic()
        if not verify:
            return UploadReport(len(items), t_up - t0, t_up - t0, 0.0, attempt, up.stats,
                                up.ack_result, waits)
        got = await download(link, target_system, target_component=target_component,
                             mission_type=mission_type, params=params)
        bad = _first_mismatch(up.items, got, compare_home, ardupilot)
        t_end = time.monotonic()
        if bad is None:
            logger.info("upload: %d items verified in %.2f s (%s)", len(items), t_end - t0,
                        up.stats)
            return UploadReport(len(items), t_end - t0, t_up - t0, t_end - t_up, attempt,
                                up.stats, up.ack_result, waits)
        last = MissionVerifyError(up.ack_result, "verify", bad,
                                  f"read back {len(got)} items, sent {len(items)}")
        logger.warning("upload attempt %d: %s", attempt, last)
    assert last is not None
    raise last


async def download(link: Channel, target_system: int, *, target_component: int = 1,
                   mission_type: int = MissionType.MISSION,
                   params: TransferParams = TransferParams()) -> list[MissionItem]:  # noqa: B008 (frozen)
    """Download the vehicle's mission (or fence/rally) items, seq 0..n-1."""
    m = DownloadMachine(target_system=target_system, target_component=target_component,
                        mission_type=mission_type, params=params)
    await run_machine(link, m)
    return m.items


async def clear(link: Channel, target_system: int, *, target_component: int = 1,
                mission_type: int = MissionType.MISSION,
                params: TransferParams = TransferParams(), timeout_s: float = 5.0) -> None:  # noqa: B008 (frozen)
    """Clear the vehicle's items with MISSION_CLEAR_ALL (confirmed by MISSION_ACK)."""
    m = ClearMachine(target_system=target_system, target_component=target_component,
                     mission_type=mission_type, params=params, timeout_s=timeout_s)
    await run_machine(link, m)
