"""Perception: the pinhole camera, its frames, and what the robot senses after a step.

The GPIS's visual labels (:mod:`online_gpis.gpis.labels`), the trackers (:mod:`online_gpis.tracking`)
and the tasks' cameras all use these types; none of them imports a simulator.
"""

from online_gpis.perception.camera import Camera, look_at_camera
from online_gpis.perception.frame import Frame, Sensors

__all__ = ["Camera", "Frame", "Sensors", "look_at_camera"]
