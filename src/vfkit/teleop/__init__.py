"""Master side: master devices, the camera-frame relative-motion mapping, force feedback."""

from vfkit.teleop.feedback import ForceFeedback, guide_error
from vfkit.teleop.master import CameraFrame, MasterDevice, RelativeMapping, default_camera

__all__ = [
    "CameraFrame",
    "ForceFeedback",
    "MasterDevice",
    "RelativeMapping",
    "default_camera",
    "guide_error",
]
