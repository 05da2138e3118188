"""The simulated ArduPilot flight controller and the process that runs it.

:mod:`~sitl.autopilot.autopilot` (:class:`Autopilot`, sans-I/O MAVLink dispatch) with its
per-link streams and parameter protocol (``channel``), command handlers (``commands``),
telemetry builders (``telemetry``), parameters (``params``), mission storage and protocol
(``mission``), distance-triggered camera (``trigger``); the vehicle (``vehicle``: boot,
modes, arming, GUIDED) with its start-up checks (``prearm``), mission executor
(``mission_exec``), copter flight control (``flight``), kinematics (``physics``),
ArduPilot ``Location`` maths (``geo``) and the rover's driving (:mod:`sitl.autopilot.rover`);
the vehicle process: TCP/UDP links (``links``), signing, link faults and the main loop
(``runner``).
"""

from __future__ import annotations

__all__ = ["Autopilot", "CameraEvent"]


def __getattr__(name: str):  # lazy: ``import sitl.autopilot.geo`` does not load the autopilot
    if name in __all__:
        from sitl.autopilot import autopilot

        return getattr(autopilot, name)
    raise AttributeError(name)
