""" "Why VFI" (paper Section III; docs/paper.md): a tooltip held on a moving plane.

One arm (R1 of the standard workspace), plane normal z, offset
d(t) = d0 + 10 mm sin(2 pi 0.1 t); d0 is chosen so the tooltip starts 30 mm above it. The
operator's circle (radius 10 mm in the xy plane, 8 s period, with a little seeded hand
tremor) is generated once and replayed for each method. Same objective and gains; only the
plane constraint differs: the VFI (with the residual, the plane's velocity as feed-forward)
and Kapoor et al.'s (no velocity term). Run at the paper's eta_d = 30 and at eta_d = 1,
where Kapoor's analytic lag A w / sqrt(eta_d^2 + w^2) is 5.3 mm (the paper's 5.27 mm).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.constraints import JointLimits, SinusoidalOffset, moving_plane
from vfkit.controller import Controller
from vfkit.fileio import atomic_path, save_figure, write_json
from vfkit.objectives import Damping, Pose, PoseTracking
from vfkit.presets import WHY_VFI, WhyVFIPreset
from vfkit.quat import Array
from vfkit.workspace import Workspace, build_workspace


def operator_circle(p: WhyVFIPreset, *, n: int, dt: float, seed: int = 0) -> Array:
    """The recorded operator circle: xy offsets (m), n x 2, with 0.05 mm tremor at 10 Hz."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    w = 2 * np.pi / p.circle_period_s
    r = p.circle_radius_mm * 1e-3
    ramp = np.clip(t / 1.0, 0.0, 1.0)  # the hand starts from rest over 1 s
    phase = rng.uniform(0, 2 * np.pi, 2)
    trem = 0.05e-3 * np.column_stack(
        [np.sin(2 * np.pi * 10 * t + phase[0]), np.sin(2 * np.pi * 10.7 * t + phase[1])]
    )
    circle = np.column_stack([r * (np.cos(w * t) - 1.0), r * np.sin(w * t)]) * ramp[:, None]
    return circle + trem


def run_plane(
    *,
    eta_d: float,
    use_residual: bool,
    preset: WhyVFIPreset = WHY_VFI,
    dt: float = 1e-3,
    duration_s: float | None = None,
    seed: int = 0,
    workspace: Workspace | None = None,
) -> dict[str, Any]:
    """Distance (m, signed) of the tooltip to the moving plane over time, and the status counts
    (R1 of ``workspace``, by default the infant-thorax set-up)."""
    ws = workspace or build_workspace()
    robot = ws.robots[0]
    q = ws.q0[: robot.n].copy()
    s0 = robot.state(q)
    d0 = float(s0.t[2]) - preset.start_distance_mm * 1e-3
    offset = SinusoidalOffset(
        d0_m=d0, amplitude_m=preset.d_amplitude_mm * 1e-3, frequency_hz=preset.d_frequency_hz
    )
    ctrl = Controller(
        robots=[robot],
        constraints=moving_plane(
            arm=0, normal=np.array([0.0, 0.0, 1.0]), offset=offset, eta=eta_d, use_residual=use_residual
        ),
        objectives=[
            PoseTracking(arm=0, weight=1.0, alpha=preset.alpha, eta=preset.eta),
            Damping(arms=[0], weight=1.0, lam=preset.damping),
        ],
        joint_limits=JointLimits([robot], q_dot_max=preset.q_dot_max),
    )
    T = preset.duration_s if duration_s is None else duration_s
    n = int(round(T / dt))
    circ = operator_circle(preset, n=n, dt=dt, seed=seed)
    dist = np.zeros(n)
    failures = 0
    for k in range(n):
        t = k * dt
        target = s0.t + np.array([circ[k, 0], circ[k, 1], 0.0])
        res = ctrl.step(q, t, [Pose(target, s0.r)])
        d, _ = offset(t)
        dist[k] = float(res.states[0].t[2]) - d
        failures += res.status != "optimal"
        q = q + dt * res.q_dot
    return {"t": np.arange(n) * dt, "distance_m": dist, "qp_failures": failures}


def summarize(t: Array, dist: Array, *, eta_d: float, preset: WhyVFIPreset = WHY_VFI) -> dict[str, float]:
    after = t >= 10.0
    w = 2 * np.pi * preset.d_frequency_hz
    A = preset.d_amplitude_mm
    conv = np.flatnonzero(np.abs(dist) * 1e3 <= 0.5)
    return {
        "eta_d": eta_d,
        "initial_distance_mm": float(dist[0] * 1e3),
        "max_abs_distance_mm_after_10s": float(np.max(np.abs(dist[after])) * 1e3)
        if after.any()
        else float("nan"),
        "time_to_0p5mm_s": float(t[conv[0]]) if conv.size else float("nan"),
        "analytic_kapoor_lag_mm": float(A * w / np.sqrt(eta_d**2 + w**2)),
    }


def run_why_vfi(
    out: str | Path, *, duration_s: float | None = None, progress: Any = None,
    workspace: Workspace | None = None, why: WhyVFIPreset = WHY_VFI,
) -> dict[str, Any]:
    """Write why_vfi.csv, why_vfi.json and why_vfi.png into ``out``; return the json dict.
    ``why``: the plane's parameters (the package's ``[why_vfi]``, or a --config file's)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, dict[str, Any]] = {}
    cases = (
        ("vfi", why.eta_d, True),
        ("kapoor", why.eta_d, False),
        ("vfi_eta_d_1", 1.0, True),
        ("kapoor_eta_d_1", 1.0, False),
    )
    for key, eta_d, resid in cases:
        runs[key] = run_plane(
            eta_d=eta_d, use_residual=resid, duration_s=duration_s, workspace=workspace, preset=why
        )
        runs[key]["eta_d"] = eta_d
        if progress is not None:
            progress.update(1)
    t = runs["vfi"]["t"]
    summary = {}
    for key, r in runs.items():
        s = summarize(r["t"], r["distance_m"], eta_d=r["eta_d"], preset=why)
        s["qp_failures"] = int(r["qp_failures"])
        summary[key] = s
    with atomic_path(out / "why_vfi.csv") as tmp, open(tmp, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["time_s"] + [f"{k}_distance_mm" for k in runs])
        cols = [runs[k]["distance_m"] * 1e3 for k in runs]
        for i in range(len(t)):
            wr.writerow([f"{t[i]:.3f}"] + [f"{c[i]:.6f}" for c in cols])
    write_json(out / "why_vfi.json", summary, indent=2)
    _figure(out / "why_vfi.png", runs, why.eta_d)
    return summary


def _figure(path: Path, runs: dict[str, dict[str, Any]], eta_d: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 8.5), sharex=True)
    panels = (
        ("vfi", "kapoor", eta_d, (-8, 32), f"eta_d = {eta_d:g}" + (" (paper's table)" * (eta_d == 30))),
        ("vfi", "kapoor", eta_d, (-0.3, 0.3), f"eta_d = {eta_d:g}, zoom"),
        ("vfi_eta_d_1", "kapoor_eta_d_1", 1.0, (-8, 32), "eta_d = 1 (matches the paper's 5.27 mm lag)"),
    )
    for ax, (a, b, _eta, ylim, title) in zip(axes, panels):
        t = runs[a]["t"]
        ax.plot(t, runs[b]["distance_m"] * 1e3, label="Kapoor et al. (no velocity term)", color="tab:red")
        ax.plot(t, runs[a]["distance_m"] * 1e3, label="VFI (with residual)", color="tab:blue")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel("distance to plane [mm]")
        ax.set_title(title)
        ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Tooltip held on a moving plane d(t) = d0 + 10 mm sin(2 pi 0.1 t)")
    # one legend for the three panels, above them: inside a panel it covered the zoom's curves
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=2, bbox_to_anchor=(0.5, 0.955), frameon=False)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.93))
    save_figure(fig, path, dpi=120)
    plt.close(fig)
