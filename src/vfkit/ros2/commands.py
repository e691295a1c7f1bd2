"""`vfkit ros2 run | fake-robot | fake-master`: the live node and its hardware stand-ins."""

from __future__ import annotations

import argparse
import json
from typing import Any


def _needs_cyclone() -> None:
    try:
        import cyclonedds  # noqa: F401
    except ImportError:
        # imported here, not at the top: `vfkit --help` and other commands start fast
        from vfkit.errors import ConfigError

        raise ConfigError("vfkit ros2", "cyclonedds missing", "pip install 'vfkit[ros2]'") from None


def _config(args: argparse.Namespace) -> Any:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.ros2.config import load_config

    return load_config(args.config, args.profile)


def _workspace(args: argparse.Namespace) -> Any:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.cliutil import workspace_from_args
    from vfkit.workspace import build_workspace

    return workspace_from_args(args) or build_workspace()


def _rate(text: str) -> float | None:
    """``--record-rate-hz``: a number of Hz > 0, or 'all' (every cycle: None)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.errors import ConfigError

    if text.strip().lower() in ("all", "every"):
        return None
    try:
        v = float(text)
    except ValueError:
        raise ConfigError("--record-rate-hz", text, "a rate in Hz > 0, or 'all' (every cycle)") from None
    return v  # range checked against the loop's rate by vfkit.ros2.telemetry


def _q0(text: str | None) -> Any:
    """``--q0``: comma-separated joint positions (rad) of both arms."""
    if text is None:
        return None
    import numpy as np

    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.errors import ConfigError

    try:
        q = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ConfigError("--q0", text, "comma-separated joint positions in rad") from None
    if not np.isfinite(q).all():
        raise ConfigError("--q0", text, "finite joint positions in rad")
    return q


def _seconds(v: float | None) -> float | None:
    """``--seconds``: None (until Ctrl-C) or a finite duration > 0."""
    import math

    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.errors import ConfigError

    if v is not None and not (math.isfinite(v) and v > 0):
        raise ConfigError("--seconds", v, "a duration > 0 s")
    return v


def _run(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.web import check_bind

    if args.foxglove is not None:
        check_bind(args.foxglove_host, allow_remote=args.allow_remote, flag="--foxglove-host",
                   grants="watch the robots' live state")
    _needs_cyclone()
    from vfkit.presets import resolve_preset
    from vfkit.ros2.live import run_live

    out = run_live(
        preset=resolve_preset(args.preset, args.config),
        workspace=_workspace(args),
        config=_config(args),
        duration_s=args.seconds,
        ready_timeout_s=args.ready_timeout,
        record=args.record,
        record_rate_hz=_rate(args.record_rate_hz),
        foxglove_port=args.foxglove,
        foxglove_host=args.foxglove_host,
        foxglove_rate_hz=args.foxglove_rate_hz,
    )
    print(json.dumps(out, indent=1), flush=True)
    return _exit_status(out)


def _exit_status(out: dict[str, Any]) -> int:
    """0 after --seconds; 130 after Ctrl-C and 143 after SIGTERM, saying what was kept
    (docs/index.md): the summary above and, with --record, the finished bag."""
    import sys

    how = out.get("stopped_by", "")
    if how not in ("SIGINT", "SIGTERM"):
        return 0
    kept = "kept: the summary above"
    rec = (out.get("telemetry") or {}).get("record") if isinstance(out.get("telemetry"), dict) else None
    if rec:
        kept += f" and the recording {rec}"
    what = "interrupted (Ctrl-C)" if how == "SIGINT" else "terminated (SIGTERM)"
    print(f"vfkit: {what}: {kept} ({out.get('commands_sent', 0)} commands sent)", file=sys.stderr, flush=True)
    return 130 if how == "SIGINT" else 143


def _fake_robot(args: argparse.Namespace) -> int:
    if args.servo is not None:  # a bad name: refused before anything starts
        # imported here, not at the top: `vfkit --help` and other commands start fast
        from vfkit.controller.servo import get_servo

        get_servo(args.servo, where="--servo")
    _needs_cyclone()
    from vfkit.ros2.fakes import FakeRobot

    fr = FakeRobot(
        workspace=_workspace(args),
        config=_config(args),
        latency_ms=args.latency_ms,
        dropout=args.dropout,
        q0=_q0(args.q0),
        servo=args.servo,
    )
    print(json.dumps(fr.run(_seconds(args.seconds), record=args.record)))
    return 0


def _fake_master(args: argparse.Namespace) -> int:
    _needs_cyclone()
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.ros2.fakes import FakeMaster
    from vfkit.sim.master_csv import read_master_csv

    fm = FakeMaster(recording=read_master_csv(args.master_csv), config=_config(args))
    print(json.dumps(fm.run(wait_s=args.wait, log=args.log, duration_s=_seconds(args.seconds))))
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.cliutil import add_config_workspace

    p = sub.add_parser("ros2", help="the live ROS 2 node and its stand-ins (docs/ros2.md)")
    s = p.add_subparsers(dest="ros2_command", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        add_config_workspace(q, tables=" and a [ros2] table (profile, topics, rates, watchdogs)")
        q.add_argument(
            "--profile",
            choices=("sas", "crtk"),
            default=None,
            help="robot topics as sas_robot_driver's or CRTK's (default: the [ros2] table's, else sas)",
        )
        q.add_argument(
            "--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)"
        )

    r = s.add_parser(
        "run", help="the 1 kHz node: masters in, QP step, robot commands and master wrenches out"
    )
    r.add_argument("--preset", required=True, help="A1, A2, A3, B1, B2 or a preset of --config (required)")
    common(r)
    r.add_argument(
        "--ready-timeout",
        type=float,
        default=10.0,
        help="seconds to wait for both arms' joint states (and limits) (default 10)",
    )
    r.add_argument(
        "--record",
        default=None,
        metavar="OUT.mcap",
        help="write the channels of vfkit export (docs/export.md) to this ROS 2 bag while running; "
        "OUT.partial.mcap until the node stops",
    )
    r.add_argument(
        "--record-rate-hz",
        default="100",
        metavar="HZ",
        help="steps per second recorded, or 'all' for every cycle (default 100; about 0.25 ms of CPU "
        "per recorded step)",
    )
    r.add_argument(
        "--foxglove",
        type=int,
        default=None,
        metavar="PORT",
        help="stream the same channels to Foxglove (WebSocket server on PORT; 0: any free port)",
    )
    r.add_argument(
        "--foxglove-host", default="127.0.0.1",
        help="the address the Foxglove server binds (default 127.0.0.1, loopback only)",
    )
    r.add_argument("--allow-remote", action="store_true",
                   help="allow a --foxglove-host beyond loopback (default off; docs/security.md)")
    r.add_argument(
        "--foxglove-rate-hz", type=float, default=50.0, metavar="HZ",
        help="steps per second streamed (default 50)",
    )
    r.set_defaults(func=_run, hard_exit=True)
    f = s.add_parser("fake-robot", help="two simulated arms behind a sas (or CRTK) driver's topics")
    common(f)
    f.add_argument("--latency-ms", type=float, default=0.0, help="delay of the joint states (default 0)")
    f.add_argument(
        "--dropout", type=float, default=0.0, help="fraction of joint-state samples dropped (default 0)"
    )
    f.add_argument("--record", default=None, metavar="FILE.npz", help="save the published t, q on exit")
    f.add_argument(
        "--servo", default=None, metavar="NAME",
        help="the arms behind this servo preset (ideal, industrial, surgical; default: the workspace's "
        "[workspace.R*.servo], else ideal; docs/controller.md)",
    )
    f.add_argument(
        "--q0", default=None, metavar="Q1,...,Qn",
        help="the arms' joint positions at start, rad (default the workspace's q0)",
    )
    f.set_defaults(func=_fake_robot, hard_exit=True)
    m = s.add_parser("fake-master", help="two haptic devices replaying a recorded master CSV")
    common(m)
    m.add_argument("--master-csv", required=True, help="the recording (the columns of vfkit simulate)")
    m.add_argument(
        "--wait", type=float, default=30.0, help="seconds to wait for the node's first wrench (default 30)"
    )
    m.add_argument("--log", default=None, metavar="FILE.npz", help="save the wrenches received on exit")
    m.set_defaults(func=_fake_master, hard_exit=True)
