"""Objective terms: pose tracking, damping and the trajectory guidance cylinder."""

from vfkit.objectives.base import (
    Damping,
    JointTracking,
    ObjectiveTerm,
    Pose,
    PoseTracking,
)
from vfkit.objectives.guidance import GuidanceCylinder

__all__ = [
    "Damping",
    "GuidanceCylinder",
    "JointTracking",
    "ObjectiveTerm",
    "Pose",
    "PoseTracking",
]
