"""Mission, fence and rally transfer: pure state machines and a thin async driver.

Each machine is sans-I/O: ``start(now)`` and ``step(msg_or_None, now)`` return the messages
to send; ``None`` is a clock tick. ``deadline`` says when the next tick is due. When
``done`` is set, ``error`` is ``None`` (success) or the :class:`MissionTransferError` to raise.

Upload (:class:`UploadMachine`) is built for lossy links and ArduPilot's server
(``MissionItemProtocol.cpp``): it resends MISSION_COUNT on its own short timer until the first
request; answers MISSION_REQUEST and MISSION_REQUEST_INT with MISSION_ITEM_INT (duplicates
too); streams a window of items ahead of the awaited one (go-back-N, the vehicle's requests
are cumulative acks); resends from the awaited seq on an RTT-adaptive timer well under the
vehicle's 1 s re-request and also as soon as an INVALID_SEQUENCE NACK shows a gap; ignores
those NACKs otherwise; restarts after OPERATION_CANCELLED. It never trusts the final ACK alone:
:func:`upload` always verifies by download (:class:`DownloadMachine`, pipelined requests
with resends) and compares with :func:`~autopilot_bridge.types.items_equal`.

The package is split by concern, and every public name is re-exported here:
:mod:`~autopilot_bridge.mission_transfer.machine` (:class:`TransferParams`, the RTT
estimator and the machines' common base),
:mod:`~autopilot_bridge.mission_transfer.upload_machine` (:class:`UploadMachine`),
:mod:`~autopilot_bridge.mission_transfer.download_machine` (:class:`DownloadMachine`,
:class:`ClearMachine`), :mod:`~autopilot_bridge.mission_transfer.verify` (read-back
comparison under ArduPilot's storage rules) and
:mod:`~autopilot_bridge.mission_transfer.driver` (:func:`run_machine`, :func:`upload`,
:func:`download`, :func:`clear`, :class:`UploadReport`).
"""

from __future__ import annotations

import logging

from autopilot_bridge.mission_transfer.download_machine import ClearMachine, DownloadMachine
from autopilot_bridge.mission_transfer.driver import (
    UploadReport,
    clear,
    download,
    run_machine,
    upload,
)
from autopilot_bridge.mission_transfer.machine import MISSION_MESSAGES, TransferParams
from autopilot_bridge.mission_transfer.upload_machine import UploadMachine
from autopilot_bridge.mission_transfer.verify import (
    AP_LOCATION_COMMANDS,  # noqa: F401 - public, re-exported
    ardupilot_item_matches,
)

__all__ = [
    "MISSION_MESSAGES",
    "ClearMachine",
    "DownloadMachine",
    "TransferParams",
    "UploadMachine",
    "UploadReport",
    "ardupilot_item_matches",
    "clear",
    "download",
    "run_machine",
    "upload",
]

logger = logging.getLogger(__name__)
