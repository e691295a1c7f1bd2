"""`vfkit simulate`: replay a recorded master CSV through a preset."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.cliutil import add_config_workspace, add_force, add_out
from vfkit.fileio import write_json
from vfkit.presets import resolve_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.master_csv import read_master_csv
from vfkit.teleop.cycle import TeleopCycle
from vfkit.teleop.metrics import trial_metrics


def simulate(
    *,
    preset_name: str,
    master_csv: str | Path,
    out: str | Path,
    dt: float = 1e-3,
    anatomy_mesh: str | Path | None = None,
    mesh_units: str = "m",
    config_path: str | Path | None = None,
    workspace: Any = None,
    recording: Any = None,
) -> dict[str, Any]:
    """Replay the masters of ``master_csv`` through preset ``preset_name`` (built in, or
    defined in the TOML ``config_path``) in ``workspace`` (default: the infant thorax);
    write log + metrics.json.

    With ``anatomy_mesh`` (STL or OBJ) the instrument-anatomy collisions are measured against
    that mesh instead of the parametric thorax. ``recording``: the masters already read (a
    ROS 2 bag's, vfkit.interop.bag_masters) instead of ``master_csv``."""
    rec = recording if recording is not None else read_master_csv(master_csv)
    scene_options: dict[str, Any] = {}
    if anatomy_mesh is not None:
        # imported here, not at the top: `vfkit --help` and other commands start fast
        from vfkit.mjscene import load_mesh

        load_mesh(Path(anatomy_mesh), units=mesh_units)  # refuse a bad mesh before simulating
        scene_options = {"anatomy_mesh": anatomy_mesh, "mesh_units": mesh_units}
    preset = resolve_preset(preset_name, config_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    origin: list[np.ndarray] = []

    def source(t: float, tele: TeleopCycle) -> bool:
        s = rec.sample(t)
        if s is None:
            return False
        pos, ori, cl, vel = s
        if not origin:  # the first sample is where the masters are when the mapping was anchored
            origin.extend(p.copy() for p in pos)
            for i in range(2):
                m = tele.mappings[i]
                m.master_anchor_p = pos[i].copy()
                m.master_anchor_r = ori[i].copy()
        for i in range(2):
            dev = tele.masters[i]
            dev.position, dev.orientation, dev.clutch, dev.velocity = pos[i], ori[i], cl[i], vel[i]
        return True

    spec = TrialSpec(
        preset=preset, profile=None, seed=0, log_path=str(out / "trial"), dt=dt, workspace=workspace
    )
    r = run_trial(
        spec, master_source=source, duration_s=float(rec.t[-1]) + dt, stop_at_completion=False,
        row_extremes=True,
    )
    ws = r["workspace"]
    m = trial_metrics(
        r["log"], r["meta"], preset=preset, entry_points=ws.entry_points, thorax=ws.thorax, workspace=ws,
        scene_options=scene_options,
    )
    after = m["max_lvf_violation_after_entry_mm"]
    metrics = {
        "preset": preset_name,
        "duration_s": float(rec.t[-1]),
        "min_shaft_distance_mm": m["min_shaft_distance_mm"],
        "max_rcm_distance_mm": m["max_rcm_distance_mm_per_arm"],
        "max_lvf_violation_mm": after if np.isfinite(after) else m["max_lvf_violation_mm"],
        "joint_limit_violations": m["joint_limit_violations"],
        "qp_failures": m["qp_failures"],
        "qp_failure_kinds": r["meta"]["qp_failure_kinds"],
        "relaxed_steps": r["meta"]["relaxed_steps"],
        "relaxed_rows": r["meta"]["relaxed_rows"],
        "nonfinite_outputs": m["nonfinite_outputs"],
        "mean_error_mm": m["mean_error_mm"],
        "shaft_collisions": m["shaft_collisions"],
        "anatomy_collisions": m["anatomy_collisions"],
        "completion_time_s": m["completion_time_s"] if m["completed"] else None,
        "mean_force_n": m["mean_force_n"],
        "peak_force_n": m["peak_force_n"],
        "real_time_factor": r["meta"]["real_time_factor"],
        "log": str(out / "trial.npz"),
        "anatomy": str(anatomy_mesh or ws.anatomy_mesh or "parametric thorax"),
        # every constraint row (the preset's and the file's), by label: its worst distance, its
        # smallest margin (signed room to the boundary, < 0 crossed) and bound; vfkit.sim.rowstats
        "rows": r["meta"]["rows"],
        "rows_without_distance": r["meta"]["rows_without_distance"],
    }
    write_json(out / "metrics.json", metrics, indent=2)
    return metrics


def _cmd(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.cliutil import check_out, workspace_from_args

    check_out(args, "simulate")
    m = simulate(
        preset_name=args.preset, master_csv=args.master_csv or args.master_bag, out=args.out,
        anatomy_mesh=args.anatomy_mesh, mesh_units=args.mesh_units, config_path=args.config,
        workspace=workspace_from_args(args), recording=_bag(args),
    )
    print(json.dumps(m, indent=2))
    return 0


def _bag(args: argparse.Namespace) -> Any:
    """``--master-bag`` and its topics: the recording (None: a CSV; vfkit.interop.bag_masters)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.interop.bag_masters import recording_from_cli

    return recording_from_cli(args.master_csv, args.master_bag, args.pose_topics, args.button_topics)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("simulate", help="replay a recorded master CSV through a preset")
    p.add_argument("--preset", required=True, help="A1, A2, A3, B1, B2 or a preset of --config (required)")
    add_config_workspace(p)
    p.add_argument(
        "--master-csv", default=None,
        help="the recorded masters (default none: this or --master-bag is required): t [s], m1_x..m1_z [m], "
        "m1_qw..m1_qz, m2_..., optional m1_clutch, m2_clutch (docs/index.md)",
    )
    p.add_argument(
        "--master-bag", default=None, metavar="BAG",
        help="or a ROS 2 bag (rosbag2 folder, .mcap or .db3) with --pose-topics (default none: this or "
        "--master-csv is required; docs/ros2.md)",
    )
    p.add_argument("--pose-topics", default=None, metavar="M1,M2",
                   help="the bag's two PoseStamped (CRTK measured_cp) or TransformStamped topics (default "
                   "none: required with --master-bag)")
    p.add_argument("--button-topics", default=None, metavar="M1,M2",
                   help="the bag's two Joy topics (button 0: clutch; default: no clutch)")
    add_out(p, "output directory: trial.npz, trial.json, metrics.json")
    add_force(p, resume=False)
    p.add_argument(
        "--anatomy-mesh", default=None,
        help="an STL or OBJ anatomy for the collision metrics (default: the workspace's, else the "
        "parametric thorax)",
    )
    p.add_argument(
        "--mesh-units", default="m", choices=("m", "mm"), help="units of the mesh file (default m)"
    )
    p.set_defaults(func=_cmd)
