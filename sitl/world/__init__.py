"""The synthetic disaster world: a georeferenced orthophoto with road ground truth.

:mod:`~sitl.world.world` generates and loads a world folder (``generate_world``,
``load_world``); ``roads`` makes the road network and its blockages, ``route`` the
suggested rover start and goal, ``paint`` (with ``paint_ground``, ``paint_objects`` and
``canvas``) rasterises it, ``obstacles`` is the rover's obstacle raster and ``geo`` the
UTM / raster georeference helpers.
"""

from __future__ import annotations

__all__ = ["World", "WorldError", "generate_world", "load_world"]


def __getattr__(name: str):  # lazy: ``import sitl.world.geo`` does not load cv2/scipy
    if name in __all__:
        from sitl.world import world

        return getattr(world, name)
    raise AttributeError(name)
