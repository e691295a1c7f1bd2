"""Benchmark: Controller.step for the A3 preset along a double-loop trajectory.

Prints the median and p99 time of one step (split into state, build and solve) over at
least 10,000 steps, the same for a baseline in the style of the dqrobotics examples
(every row rebuilt from DQ objects each step, solved with DQ_QuadprogSolver), measured in
the same run, and their ratio; then the step time as extra VFI rows are added.

    python benchmarks/controller_step.py [--steps 10000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from dqrobotics import DQ, E_, cross, dot, k_, vec4
from dqrobotics.robot_modeling import DQ_Kinematics
from dqrobotics.solvers import DQ_QuadprogSolver
from dqrobotics.utils import DQ_Geometry

from vfkit.constraints import EntrySphere
from vfkit.fixtures import get_preset, make_controller
from vfkit.objectives import Pose
from vfkit.workspace import build_workspace


def double_loop_targets(ws, ctrl, steps: int, dt: float):
    s0 = ctrl.states(ws.q0)
    l1 = s0[0].l
    u = s0[1].t - s0[0].t
    ax = float(u @ l1)
    u = u - ax * l1
    r = np.linalg.norm(u)
    u /= r
    v = np.cross(l1, u)
    T = steps * dt
    out = []
    for k in range(steps):
        ang = 4 * np.pi * k * dt / T
        p = s0[0].t + ax * l1 + r * (np.cos(ang) * u + np.sin(ang) * v)
        out.append([Pose(s0[0].t, s0[0].r), Pose(p, s0[1].r)])
    return out


def run_vfkit(ctrl, q0, targets, dt):
    q = q0.copy()
    st, bu, so, tot = [], [], [], []
    for k, tg in enumerate(targets):
        t0 = time.perf_counter()
        res = ctrl.step(q, k * dt, tg)
        tot.append(time.perf_counter() - t0)
        st.append(res.state_time_s)
        bu.append(res.build_time_s)
        so.append(res.solve_time_s)
        q = q + dt * res.q_dot
    return np.array(tot), np.array(st), np.array(bu), np.array(so)


class DQBaseline:
    """The same A3 QP, written the way the dqrobotics examples do it: DQ objects and
    DQ_Kinematics distance Jacobians for every row, numpy objective, DQ_QuadprogSolver."""

    def __init__(self, ws, preset):
        self.ws = ws
        self.p = preset
        self.kins = [r.kinematics for r in ws.robots]
        self.L = ws.robots[0].instrument.length_m
        self.solver = DQ_QuadprogSolver()
        self.entry = [DQ([0.0, *e]) for e in ws.entry_points]
        self.qmin = np.concatenate([r.q_min for r in ws.robots])
        self.qmax = np.concatenate([r.q_max for r in ws.robots])
        self.vmax = np.concatenate([r.q_dot_max for r in ws.robots])

    def step(self, q, t, targets):
        p = self.p
        t0 = time.perf_counter()
        arms = []
        for i, kin in enumerate(self.kins):
            qi = q[6 * i : 6 * i + 6]
            x = kin.fkm(qi)
            J = kin.pose_jacobian(qi)
            Jt = DQ_Kinematics.translation_jacobian(J, x)
            Jr = DQ_Kinematics.rotation_jacobian(J)
            Jl = DQ_Kinematics.line_jacobian(J, x, k_)
            tr = x.translation()
            r = x.rotation()
            l = r * k_ * r.conj()
            line = l + E_ * cross(tr, l)
            start = tr - self.L * l
            Js = Jt - self.L * Jl[:4]
            arms.append((x, J, Jt, Jr, Jl, tr, r, l, line, start, Js))
        t1 = time.perf_counter()
        # objective: gamma (beta F1 + (1-beta) F2) + (1-gamma)(G1 + G2) + damping (as vfkit)
        H = np.zeros((12, 12))
        f = np.zeros(12)
        w = [p.gamma * p.beta, p.gamma * (1 - p.beta)]
        for i, (_x, _J, Jt, Jr, _Jl, tr, r, _l, _line, _start, _Js) in enumerate(arms):
            sl = slice(6 * i, 6 * i + 6)
            td = DQ([0.0, *targets[i].t])
            rd = DQ(targets[i].r)
            et = vec4(tr - td)
            er = vec4(r - rd) if vec4(r) @ vec4(rd) >= 0 else vec4(r + rd)
            H[sl, sl] += w[i] * (p.alpha * Jt.T @ Jt + (1 - p.alpha) * Jr.T @ Jr + p.damping**2 * np.eye(6))
            f[sl] += w[i] * p.eta * (p.alpha * Jt.T @ et + (1 - p.alpha) * Jr.T @ er)
        a1, a2 = arms
        J1 = DQ_Kinematics.line_to_point_distance_jacobian(a1[4], a1[8], a2[5])
        J2 = DQ_Kinematics.point_to_line_distance_jacobian(a2[2], a2[5], a1[8])
        Dg = DQ_Geometry.point_to_line_squared_distance(a2[5], a1[8])
        Derr = Dg - p.r_guide_m**2
        H[:6, :6] += (1 - p.gamma) * J1.T @ J1
        H[6:, 6:] += (1 - p.gamma) * J2.T @ J2
        f[:6] += (1 - p.gamma) * p.eta_guide * Derr * J1.ravel()
        f[6:] += (1 - p.gamma) * p.eta_guide * Derr * J2.ravel()
        rows, rhs = [], []
        # entry spheres
        for i, arm in enumerate(arms):
            Jd = DQ_Kinematics.line_to_point_distance_jacobian(arm[4], arm[8], self.entry[i])
            D = DQ_Geometry.point_to_line_squared_distance(self.entry[i], arm[8])
            row = np.zeros(12)
            row[6 * i : 6 * i + 6] = Jd
            rows.append(row)
            rhs.append(p.eta_rcm * (p.d_safe_rcm_m**2 - D))
        # entry-point lateral speed (vfkit's discrete-time rows, so both QPs are the same):
        # u . de/dt with e = p x l - m, from the DQ line Jacobian
        for i, arm in enumerate(arms):
            Jl = arm[4]
            lv = vec4(arm[7])[1:]
            a = np.cross(lv, [1.0, 0, 0]) if abs(lv[0]) < 0.9 else np.cross(lv, [0, 1.0, 0])
            u = a / np.linalg.norm(a)
            v = np.cross(lv, u)
            pv = vec4(self.entry[i])[1:]
            Je = np.cross(pv, Jl[1:4].T).T - Jl[5:8]
            for d in (u, v):
                for sgn in (1.0, -1.0):
                    row = np.zeros(12)
                    row[6 * i : 6 * i + 6] = sgn * (d @ Je)
                    rows.append(row)
                    rhs.append(p.rcm_speed_max_mm_s * 1e-3)
        # shaft-shaft (segments)
        Jseg = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
            a1[4], a1[10], a1[2], a1[8], a1[9], a1[5], a2[8], a2[9], a2[5]
        )
        Jseg2 = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
            a2[4], a2[10], a2[2], a2[8], a2[9], a2[5], a1[8], a1[9], a1[5]
        )
        Dss = DQ_Geometry.line_segment_to_line_segment_squared_distance(a1[8], a1[9], a1[5], a2[8], a2[9], a2[5])
        rows.append(np.concatenate((-Jseg.ravel(), -Jseg2.ravel())))
        rhs.append(p.eta_d * (Dss - p.r_min_m**2))
        # LVF cylinder
        rows.append(np.concatenate((J1.ravel(), J2.ravel())))
        rhs.append(p.eta_d * (p.r_max_m**2 - Dg))
        # LVF planes: plane of normal l1 through t1, point t2
        Jpl = DQ_Kinematics.plane_jacobian(a1[1], a1[0], k_)
        plane = a1[7] + E_ * dot(a1[5], a1[7])
        Jp1 = DQ_Kinematics.plane_to_point_distance_jacobian(Jpl, a2[5])
        Jp2 = DQ_Kinematics.point_to_plane_distance_jacobian(a2[2], a2[5], plane)
        s = float(vec4(dot(a2[5] - a1[5], a1[7]))[0])
        rows.append(-np.concatenate((Jp1.ravel(), Jp2.ravel())))
        rhs.append(p.eta_d * (s - p.d_pi_min_m))
        rows.append(np.concatenate((Jp1.ravel(), Jp2.ravel())))
        rhs.append(p.eta_d * (p.d_pi_max_m - s))
        # joint limits as rows
        I = np.eye(12)
        ub = np.minimum(self.vmax, p.joint_limit_gain * (self.qmax - q))
        lb = np.maximum(-self.vmax, -p.joint_limit_gain * (q - self.qmin))
        A = np.vstack((np.array(rows), I, -I))
        b = np.concatenate((rhs, ub, -lb))
        t2 = time.perf_counter()
        x = self.solver.solve_quadratic_program(H, f, A, b, None, None)
        t3 = time.perf_counter()
        return np.asarray(x), t1 - t0, t2 - t1, t3 - t2


def run_baseline(base, q0, targets, dt):
    q = q0.copy()
    tot, st, bu, so = [], [], [], []
    for k, tg in enumerate(targets):
        t0 = time.perf_counter()
        x, a, b, c = base.step(q, k * dt, tg)
        tot.append(time.perf_counter() - t0)
        st.append(a)
        bu.append(b)
        so.append(c)
        q = q + dt * x
    return np.array(tot), np.array(st), np.array(bu), np.array(so)


def fmt(name, arrs):
    tot, st, bu, so = (a * 1e6 for a in arrs)
    return (
        f"{name:<28} median {np.median(tot):7.1f} us  p99 {np.percentile(tot, 99):7.1f} us   "
        f"(state {np.median(st):5.1f}, build {np.median(bu):5.1f}, solve {np.median(so):5.1f})"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--baseline-steps", type=int, default=None)
    args = ap.parse_args()
    dt = 1e-3
    ws = build_workspace()
    preset = get_preset("A3")
    ctrl = make_controller(preset, ws)
    targets = double_loop_targets(ws, ctrl, args.steps, dt)
    run_vfkit(ctrl, ws.q0, targets[:500], dt)  # warm-up
    ours = run_vfkit(ctrl, ws.q0, targets, dt)
    base = DQBaseline(ws, preset)
    nb = args.baseline_steps or args.steps
    theirs = run_baseline(base, ws.q0, targets[:nb], dt)
    print(f"A3 double loop, {args.steps} steps (baseline {nb}), dt = 1 ms")
    print(fmt("vfkit Controller.step", ours))
    print(fmt("dqrobotics-style baseline", theirs))
    print(f"ratio (baseline / vfkit, medians): {np.median(theirs[0]) / np.median(ours[0]):.2f}x")
    print("\nstep time as VFI rows are added (entry-sphere-type rows on R1):")
    for extra in (0, 10, 50, 200):
        c = make_controller(preset, ws)
        more = []
        for k in range(extra):
            con = EntrySphere(arm=0, center=ws.entry_points[0], radius_m=0.0025 + 1e-4 * (k + 1), eta=30.0)
            con.name = f"extra.{k}"
            more.append(con)
        c2 = type(c)(
            robots=c.robots,
            constraints=list(c.constraints) + more,
            objectives=c.objectives,
            joint_limits=c.joint_limits,
        )
        r = run_vfkit(c2, ws.q0, targets[:2000], dt)
        print(f"  +{extra:<4d} rows ({c2.m:3d} total): median {np.median(r[0]) * 1e6:7.1f} us, "
              f"p99 {np.percentile(r[0], 99) * 1e6:7.1f} us")


if __name__ == "__main__":
    main()
