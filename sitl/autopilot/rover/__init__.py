"""How the simulated rover drives: ``drive`` (the per-step driver the vehicle calls), ``nav``
(ArduPilot Rover's waypoint navigation), ``path`` (track profiles and corner blends) and
``world`` (the obstacles of a world folder the rover cannot drive through)."""
