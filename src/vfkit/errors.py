"""Typed errors. Every message names the bad field, its value and what is allowed."""

from __future__ import annotations


class VfkitError(Exception):
    """Base class of every error vfkit raises on purpose."""


class ConfigError(VfkitError, ValueError):
    """A configuration value (preset, TOML file, CLI flag) is not allowed."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r} is not allowed: {allowed}")


class NonFiniteInputError(VfkitError, ValueError):
    """NaN or inf in an input of the control step (q, time, targets)."""

    def __init__(self, field: str, value: object) -> None:
        self.field = field
        self.value = value
        super().__init__(f"{field} = {value!r} is not allowed: it must be finite (no NaN or inf)")


class InputFormatError(VfkitError, ValueError):
    """A data file (master CSV, trial log) is malformed; names the line and the reason."""

    def __init__(self, path: str, line: int, reason: str) -> None:
        self.path = path
        self.line = line
        self.reason = reason
        super().__init__(f"{path}, line {line}: {reason}")


class KinematicsError(VfkitError, RuntimeError):
    """Inverse kinematics or scene set-up could not reach what was asked."""
