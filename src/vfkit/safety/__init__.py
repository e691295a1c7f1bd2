"""Safety layer: input guard, solver-fault supervision and the real-time runner."""

from vfkit.safety.guard import (
    EventLog,
    GuardConfig,
    GuardOutput,
    InputGuard,
    SafetyEvent,
    SafetySupervisor,
    SupervisedResult,
    rotation_angle,
)

__all__ = [
    "EventLog",
    "GuardConfig",
    "GuardOutput",
    "InputGuard",
    "SafetyEvent",
    "SafetySupervisor",
    "SupervisedResult",
    "rotation_angle",
]
