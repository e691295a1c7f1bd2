"""`vfkit export LOG --to OUT.mcap`: a trial log as a ROS 2 bag (MCAP; docs/export.md)."""

from __future__ import annotations

import argparse
import json
import math

from vfkit.errors import ConfigError

_EVERY = ("all", "every", "full")
_RATE_ALLOWED = "a finite rate in Hz > 0 (e.g. 100), or 'all' for every logged step"


def parse_rate(text: str | None) -> float | None:
    """``--rate-hz``: a number of Hz > 0, or 'all' (every logged step)."""
    if text is None or text.strip().lower() in _EVERY:
        return None
    try:
        v = float(text)
    except ValueError:
        raise ConfigError("--rate-hz", text, _RATE_ALLOWED) from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError("--rate-hz", text, _RATE_ALLOWED)
    return v


def parse_start(text: str) -> int:
    """``--start-time-ns``: an integer number of ns since the epoch, >= 0."""
    try:
        v = int(text)
    except ValueError:
        raise ConfigError("--start-time-ns", text, "an integer number of ns since the epoch, >= 0") from None
    if v < 0:
        raise ConfigError("--start-time-ns", text, "an integer number of ns since the epoch, >= 0")
    return v


def _cmd(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.interop.mcap_export import export_mcap
    from vfkit.outdir import prepare_out_file

    if not str(args.to).endswith(".mcap"):
        raise ConfigError("--to", args.to, "a file name ending in .mcap (rosbag2 picks its storage by it)")
    prepare_out_file(args.to, option="--to", force=args.force)
    summary = export_mcap(
        args.log, args.to, rate_hz=parse_rate(args.rate_hz), start_time_ns=parse_start(args.start_time_ns)
    )
    print(json.dumps(summary, indent=2))
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "export",
        help="write a trial log as a ROS 2 bag in MCAP format (ros2 bag, Foxglove)",
        description=(
            "Write a trial log (DIR/logs/*.npz of `vfkit study`, trial.npz of `vfkit simulate`) as one "
            "MCAP file of standard ROS 2 messages (CDR, ros2msg schemas embedded): joint states, "
            "tooltip and target poses, master forces, constraint distances and the metadata. "
            "Topics, units, frames and the time base: docs/export.md."
        ),
    )
    p.add_argument("log", metavar="LOG", help="the trial log: its .npz (or the .json beside it)")
    p.add_argument(
        "--to", required=True, metavar="OUT.mcap",
        help="the MCAP file to write (required; no default): written atomically, nothing is left if "
        "the export fails; an existing file only with --force",
    )
    p.add_argument(
        "--force", action="store_true",
        help="replace --to if it exists (default off: an existing file is refused)",
    )
    p.add_argument(
        "--rate-hz", default="all", metavar="HZ",
        help="messages per second of trial time (Hz): the first logged step at or after every 1/HZ s; "
        "default: all, every logged step (100 Hz in the logs of vfkit study and experiment; "
        "1000 Hz with --log-every 1 and in vfkit simulate's)",
    )
    p.add_argument(
        "--start-time-ns", default="0", metavar="NS",
        help="the bag time of the log's t = 0, in ns since the Unix epoch (e.g. $(date +%%s%%N)); "
        "default: 0, message times are the trial time",
    )
    p.set_defaults(func=_cmd)
