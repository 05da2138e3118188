"""ArduPilot-compatible simulated vehicles (copter and rover) speaking real MAVLink2.

``python -m sitl copter|rover [-I N] ...`` runs a vehicle that serves MAVLink
on TCP 5760 + 10*N (and 5762/5763 + 10*N), like ArduPilot SITL. The package
is a peer of the GCS: it never imports ``gcs`` or ``autopilot_bridge``.

Packages: :mod:`sitl.autopilot` (the simulated flight controller, its links and the
vehicle process; the rover's driving in :mod:`sitl.autopilot.rover`), :mod:`sitl.world`
(the synthetic disaster world), :mod:`sitl.camera` (the camera over a world: render,
geotag, follow a vehicle). :mod:`sitl.ports` holds the instance's ports and
:mod:`sitl.tools` the ``world``/``render``/``camera`` sub-commands.

Public API::

    from sitl import SitlConfig, run_sitl      # run a vehicle in-process (blocking)
    from sitl.autopilot import Autopilot       # the sans-I/O simulated flight controller
"""

from __future__ import annotations

__all__ = ["SitlConfig", "run_sitl"]


def __getattr__(name: str):  # lazy: keep ``import sitl`` cheap for the world/camera tools
    if name in __all__:
        from sitl.autopilot import runner

        return getattr(runner, name)
    raise AttributeError(name)
