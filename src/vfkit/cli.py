"""`vfkit ...`: the command line.

Sub-commands live next to the code they drive; each such module has ``register(sub)``
which adds its parsers (with ``set_defaults(func=...)``). This file only wires them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from vfkit import procs
from vfkit.errors import RunInterruptedError, VfkitError

#: modules that contribute sub-commands (each has register(subparsers))
COMMAND_MODULES = (
    "vfkit.commands_core",
    "vfkit.experiments.commands",
    "vfkit.viz.commands",
    "vfkit.sim.commands",
    "vfkit.safety.commands",
    "vfkit.sweep.commands",
    "vfkit.interop.commands",
    "vfkit.ros2.commands",
    "vfkit.calibrate_commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vfkit", description="Virtual-fixture assistance for robot-aided surgery (VFI + QP)."
    )
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("vfkit")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        v = "unknown (not installed)"
    parser.add_argument("--version", action="version", version=f"vfkit {v}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    rc = _run(args)
    if getattr(args, "hard_exit", False) and argv is None:
        # a ROS 2 process (vfkit ros2 ...) run as its own command: everything it writes is
        # closed by now; end without the interpreter's teardown, in which Cyclone DDS's native
        # threads and objects were once seen to crash (SIGSEGV) after a clean stop
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _run(args: argparse.Namespace) -> int:
    try:
        with procs.sigterm_raises():  # kill PID stops a run as Ctrl-C does (vfkit.procs)
            return int(args.func(args) or 0)
    except RunInterruptedError as exc:
        print(f"\nvfkit: {exc}", file=sys.stderr)
        if exc.reason == procs.TERMINATED:
            return procs.EXIT_TERMINATED
        return 130 if exc.reason == "interrupted" else 1
    except procs.Terminated:
        print(f"\nvfkit: {procs.TERMINATED}", file=sys.stderr)
        return procs.EXIT_TERMINATED
    except KeyboardInterrupt:
        print("\nvfkit: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `vfkit presets | head`: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes stdout
        return 0
    except VfkitError as exc:
        print(f"vfkit: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is None:
            raise
        # a file the command could not read or write (permissions, a folder, a full disk)
        print(f"vfkit: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
