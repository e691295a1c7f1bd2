"""`vfkit calibrate pivot|base`: a tooltip or a robot base from tracker data, written as a
``[workspace]`` table (docs/robots.md, "Calibration")."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from vfkit import calibrate as cal
from vfkit.errors import ConfigError


def _fmt(v: Any, nd: int = 3) -> str:
    return "[" + ", ".join(f"{x * 1e3:.{nd}f}" for x in v) + "]"


def _warn(command: str, msg: str) -> None:
    print(f"vfkit calibrate {command}: warning: {msg}", file=sys.stderr)


def _write(args: argparse.Namespace, command: str, table: dict[str, Any], comments: list[str]) -> None:
    """Print the table, check it loads as a workspace, and write it to --out (atomically;
    an existing file only with --force)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.fileio import write_text
    from vfkit.workspace import workspace_from_table

    out = Path(args.out) if args.out else None
    if args.update and out is None:
        raise ConfigError("--update", True, "with --out FILE (the file to update)")
    if args.update and args.force:
        raise ConfigError("--update/--force", "both",
                          "one of them: --update merges into --out, --force replaces it")
    if out is not None and out.exists() and args.update and not out.is_dir():
        table, before = cal.updated_table(out, table)
        comments = before + comments
    elif out is not None:
        from vfkit.outdir import prepare_out_file

        prepare_out_file(out, option="--out", force=args.force,
                         extra="--update to merge this calibration into it, ")
    text = cal.table_toml(table, comments)
    where = f"{out}: [workspace]" if out else "[workspace]"
    try:
        workspace_from_table(table, where=where, base_dir=out.parent if out else None)
    except ConfigError as exc:
        if "instrument" in exc.field:
            raise
        hint = (" (the start pose is not reachable from the calibrated base: give the arm tip_mm, direction "
                "or q_seed_deg, docs/toml.md)" if exc.field.endswith((".R1", ".R2")) else "")
        _warn(command, f"the table does not load as a workspace yet: {exc}{hint}")
    print()
    print(text, end="")
    if out is not None:
        write_text(out, text)
        print(f"\nwrote {out} (vfkit simulate|study|... --workspace {out})")
    else:
        print("\n(no --out: nothing written)")


def _pivot(args: argparse.Namespace) -> int:
    poses = cal.read_tracked_poses(args.file)
    r = cal.pivot_calibration(poses, min_spread_deg=args.min_spread_deg)
    line, worst = r.worst
    print(f"pivot calibration of {len(r.residuals)} poses from {args.file}")
    print(f"  rotation spread {r.spread_deg:.1f} deg about the least-rotated axis (at least "
          f"{args.min_spread_deg:g}), {r.max_angle_deg:.1f} deg between the furthest two poses")
    norm = np.linalg.norm(r.tip_offset) * 1e3
    print(f"  tip offset (tracked frame): {_fmt(r.tip_offset)} mm, |t| {norm:.3f} mm, "
          f"standard error {r.tip_std * 1e3:.3f} mm")
    print(f"  along z (the instrument length): {r.length * 1e3:.3f} mm; "
          f"off the z axis: {r.lateral * 1e3:.3f} mm")
    print(f"  pivot point (tracker frame): {_fmt(r.pivot_point)} mm")
    print(f"  residual RMS {r.rms * 1e3:.3f} mm; worst pose: line {line} ({worst * 1e3:.3f} mm)")
    warnings = list(r.warnings)
    if r.lateral > cal.LATERAL_WARN_M:
        warnings.append(
            f"the tip is {r.lateral * 1e3:.2f} mm off the tracked frame's z axis; vfkit's instrument is "
            "straight along the flange z axis (the [workspace] table has a length, no lateral offset), "
            "so only the length is written. Is the tracked frame the flange's (z along the shaft)?"
        )
    if args.instrument_length_mm is not None:
        diff = r.length * 1e3 - args.instrument_length_mm
        print(f"  against the nominal {args.instrument_length_mm:g} mm: {diff:+.3f} mm")
        if abs(diff) > cal.LENGTH_WARN_M * 1e3:
            warnings.append(
                f"the calibrated length {r.length * 1e3:.2f} mm is {diff:+.2f} mm from the nominal "
                f"{args.instrument_length_mm:g} mm (--instrument-length-mm): the calibrated one is written"
            )
    for w in warnings:
        _warn("pivot", w)
    rms = f"RMS {r.rms * 1e3:.3f} mm"
    comments = [
        f"vfkit calibrate pivot {args.file}: {len(r.residuals)} poses, {rms}, spread {r.spread_deg:.1f} deg",
        f"tip offset {_fmt(r.tip_offset)} mm (tracked frame), pivot point {_fmt(r.pivot_point)} mm (tracker)",
    ]
    _write(args, "pivot", cal.pivot_table(r, arm=args.arm), comments)
    return 0


def _base(args: argparse.Namespace) -> int:
    pairs = cal.read_point_pairs(args.file)
    r = cal.base_calibration(pairs)
    line, worst = r.worst
    q = r.quaternion
    print(f"base calibration of R{args.arm} from {len(r.residuals)} point pairs in {args.file}")
    print(f"  base position (tracker frame): {_fmt(r.position)} mm "
          f"(standard error {r.position_std * 1e3:.3f} mm)")
    print(f"  base rotation: quaternion (w, x, y, z) {np.round(q, 6).tolist()}, "
          f"yaw {r.yaw_deg:.4f} deg about z, tilt {r.tilt_deg:.4f} deg "
          f"(standard error {r.rotation_std_deg:.4f} deg)")
    print(f"  residual RMS {r.rms * 1e3:.3f} mm; worst pair: line {line} ({worst * 1e3:.3f} mm)")
    warnings = list(r.warnings)
    if r.tilt_deg > cal.TILT_WARN_DEG:
        print(f"  the base is tilted {r.tilt_deg:.2f} deg from upright: written with the rotation "
              "(base_rotation); check the tracker's vertical if the robot stands on a level floor")
    for w in warnings:
        _warn("base", w)
    comments = [
        f"vfkit calibrate base {args.file} --arm {args.arm}: {len(r.residuals)} pairs, "
        f"RMS {r.rms * 1e3:.3f} mm, worst line {line} ({worst * 1e3:.3f} mm)",
        f"base yaw {r.yaw_deg:.4f} deg, tilt {r.tilt_deg:.3f} deg; "
        "the tracker frame is taken as the world frame",
    ]
    _write(args, "base", cal.base_table(r, arm=args.arm), comments)
    return 0


def _out_force(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=None, metavar="FILE.toml",
                   help="write the [workspace] table to this TOML file (default: print it, write nothing)")
    p.add_argument("--force", action="store_true",
                   help="replace --out if it exists (default off: an existing file is refused)")
    p.add_argument("--update", action="store_true",
                   help="merge into an existing --out (e.g. both bases and the tooltip in one file): its "
                        "[workspace] keys are kept unless this calibration sets them; the file is rewritten "
                        "(comments other than its first lines are lost; default off)")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate", help="calibrate a tooltip (pivot) or a robot base (paired points) from optical-tracker "
                          "data; writes a [workspace] table",
        description="Calibration as the paper did it, with an optical tracker (docs/robots.md).",
    )
    cs = p.add_subparsers(dest="calibrate_command", required=True)
    pv = cs.add_parser(
        "pivot", help="the tooltip offset from tracked poses pivoting about the tip (least squares)",
        description=f"CSV columns: {', '.join(cal.POSE_COLUMNS)} (mm, tracker frame; unit quaternion "
                    "w, x, y, z of the tracked frame, z along the shaft).",
    )
    pv.add_argument("file", metavar="TRACKED.csv", help="the tracked poses (required)")
    pv.add_argument("--arm", type=int, choices=(1, 2), default=None,
                    help="write the length as this arm's instrument (default: both arms' instrument)")
    pv.add_argument("--instrument-length-mm", type=float, default=None, metavar="MM",
                    help="the nominal length to compare the calibrated one with (default: none)")
    pv.add_argument("--min-spread-deg", type=float, default=cal.MIN_SPREAD_DEG, metavar="DEG",
                    help="refuse poses that rotate less than this about some axis "
                         f"(default {cal.MIN_SPREAD_DEG:g})")
    _out_force(pv)
    pv.set_defaults(func=_pivot)
    bs = cs.add_parser(
        "base", help="a robot base from points paired in the robot and tracker frames (SVD, no scale)",
        description=f"CSV columns: {', '.join(cal.PAIR_COLUMNS)} (mm).",
    )
    bs.add_argument("file", metavar="PAIRS.csv", help="the paired points (required)")
    bs.add_argument("--arm", type=int, choices=(1, 2), required=True, help="the arm (1 or 2; required)")
    _out_force(bs)
    bs.set_defaults(func=_base)
