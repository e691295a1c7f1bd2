"""Typed errors. Every message names the bad field, its value and what is allowed."""

from __future__ import annotations

from typing import Any


def did_you_mean(word: str, options: Any) -> str:
    """A hint for a ``ConfigError``'s ``allowed``: ' (did you mean "X"?)' with X the option
    closest to ``word`` (difflib), or "" when none is close."""
    import difflib

    close = difflib.get_close_matches(word, list(options), n=1)
    return f' (did you mean "{close[0]}"?)' if close else ""


class VfkitError(Exception):
    """Base class of every error vfkit raises on purpose."""


class ConfigError(VfkitError, ValueError):
    """A configuration value (preset, TOML file, CLI flag) is not allowed."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r} is not allowed: {allowed}")


class TomlSyntaxError(ConfigError):
    """A TOML file that does not parse: ``FILE:LINE: reason``, as compilers say it (a
    ``ConfigError`` whose field is the file, for the code that catches those)."""

    def __init__(self, path: str, line: int, reason: str) -> None:
        self.field, self.value, self.allowed = path, "<file>", f"valid TOML ({reason})"
        self.path, self.line, self.reason = path, line, reason
        Exception.__init__(self, f"{path}:{line}: {reason} (not valid TOML)")


class NonFiniteInputError(VfkitError, ValueError):
    """NaN or inf in an input of the control step (q, time, targets)."""

    def __init__(self, field: str, value: object) -> None:
        self.field = field
        self.value = value
        super().__init__(f"{field} = {value!r} is not allowed: it must be finite (no NaN or inf)")


class InputFormatError(VfkitError, ValueError):
    """A data file (master CSV, trial log, mesh) is malformed or damaged; names the file,
    the line (``line`` 0: the file as a whole, e.g. a binary one) and the reason."""

    def __init__(self, path: str, line: int, reason: str) -> None:
        self.path = path
        self.line = line
        self.reason = reason
        super().__init__(f"{path}, line {line}: {reason}" if line > 0 else f"{path}: {reason}")


class RunInterruptedError(VfkitError):
    """A run of many trials stopped early (Ctrl-C, a killed worker, a full disk); what
    finished is kept and ``--resume`` finishes the rest."""

    def __init__(self, reason: str, kept: int, total: int, where: str) -> None:
        self.reason = reason
        self.kept = kept
        self.total = total
        self.where = where
        super().__init__(
            f"{reason}: kept {kept} of {total} finished trials in {where}; "
            "rerun the same command with --resume to finish the rest"
        )


class KinematicsError(VfkitError, RuntimeError):
    """Inverse kinematics or scene set-up could not reach what was asked."""
