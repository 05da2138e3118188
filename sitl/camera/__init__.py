"""The simulated camera over a world.

``model`` is the pinhole camera and its ground homography, ``render`` what it sees of a
world, ``exif`` the geotags, ``camera`` the triggered camera (a geotagged JPEG plus truth
per capture event), ``sequence`` offline sequences along a route, ``follow`` a picture per
CAMERA_FEEDBACK of a MAVLink vehicle (``fly`` flies a mission file for it) and ``capture``
the autopilot's worker process that takes them.
"""

from __future__ import annotations

__all__ = ["CameraModel", "CaptureEvent", "TriggeredCamera", "load_route", "render_sequence"]


def __getattr__(name: str):  # lazy: ``import sitl.camera.model`` does not load cv2/piexif
    if name in ("CaptureEvent", "TriggeredCamera"):
        from sitl.camera import camera as module
    elif name == "CameraModel":
        from sitl.camera import model as module
    elif name in ("load_route", "render_sequence"):
        from sitl.camera import sequence as module
    else:
        raise AttributeError(name)
    return getattr(module, name)
