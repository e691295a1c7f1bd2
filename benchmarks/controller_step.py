"""Benchmark: one A3 control step, vfkit against fair baselines measured in the same run.

Along the same double-loop trajectory (R2's target twice around R1's shaft) it times:

* vfkit, compiled backend (the default): ``Controller.step``;
* vfkit, reference backend (dqrobotics ``Robot.state`` + Python rows): ``backend="reference"``;
* a straightforward dqrobotics implementation of the same QP, written as a user of
  dqrobotics would: each quantity computed once per step from ``DQ_Kinematics`` /
  ``DQ_Geometry``, each row built once, joint limits as bounds, solved with daqp
  (``daqp.solve``) and, as a second variant, with dqrobotics' ``DQ_QuadprogSolver``;
* the bare daqp solve of the very QPs the compiled step solved (recorded, then replayed):
  ``daqp.solve`` from scratch, and ``daqp.Model.update + solve`` (the reused workspace);
* mink (when installed) on a comparable two-arm problem: two frame tasks, velocity,
  configuration and shaft-capsule collision limits, daqp, on the same arms (MuJoCo model
  from ``vfkit.mjscene``); none of the entry spheres, LVF, TGC or residuals.

Side by side with the compiled step, the supervised cycle as the live loop runs it
(``vfkit ros2 run``, ``vfkit realtime-check``): ``SafetySupervisor.step`` with two master
packets (fresh ``Pose`` arrays each cycle, built outside the timed call as
``follow_mappings`` builds them), i.e. input guard + ``Controller.step`` + the q and q_dot
checks, and the guard's own share in that loop (target: supervised <= 2x compiled).

Then the step time as extra VFI rows are added, and the compile cost: the first call with
an empty numba cache (a fresh process) and with a warm one.

    python benchmarks/controller_step.py [--steps 10000] [--cpu 1] [--skip-compile] [--supervised-only]
        [--arms-only] [--mesh-only]

Print only: speed is measured here, never asserted in a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import daqp
import numpy as np
from dqrobotics import DQ, E_, cross, dot, k_, vec4
from dqrobotics.robot_modeling import DQ_Kinematics
from dqrobotics.solvers import DQ_QuadprogSolver
from dqrobotics.utils import DQ_Geometry

from vfkit.constraints import EntrySphere
from vfkit.controller import Controller
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.workspace import build_workspace

DT = 1e-3


def double_loop_targets(ws, ctrl, steps: int):
    s0 = ctrl.states(ws.q0)
    l1 = s0[0].l
    u = s0[1].t - s0[0].t
    ax = float(u @ l1)
    u = u - ax * l1
    r = np.linalg.norm(u)
    u /= r
    v = np.cross(l1, u)
    T = steps * DT
    out = []
    for k in range(steps):
        ang = 4 * np.pi * k * DT / T
        p = s0[0].t + ax * l1 + r * (np.cos(ang) * u + np.sin(ang) * v)
        out.append([Pose(s0[0].t.copy(), s0[0].r.copy()), Pose(p, s0[1].r.copy())])
    return out


def run_controller(ctrl, q0, targets, record=None):
    q = q0.copy()
    tot = np.empty(len(targets))
    for k, tg in enumerate(targets):
        t0 = time.perf_counter()
        res = ctrl.step(q, k * DT, tg)
        tot[k] = time.perf_counter() - t0
        if record is not None:
            b = ctrl.buffers
            record.append((b.H.copy(), b.f.copy(), b.A.copy(), b.bupper.copy(), b.blower.copy()))
        q = q + DT * res.q_dot
    return tot


class PlainDQ:
    """The A3 QP written directly against dqrobotics: every quantity once per step, every
    row once, daqp with the joint limits as simple bounds (or DQ_QuadprogSolver, which
    has no bounds, with them as rows)."""

    def __init__(self, ws, preset, solver: str = "daqp"):
        self.p = preset
        self.kins = [r.kinematics for r in ws.robots]
        self.L = [r.instrument.length_m for r in ws.robots]
        self.solver = solver
        self.qp = DQ_QuadprogSolver() if solver == "quadprog" else None
        self.entry = [DQ([0.0, *e]) for e in ws.entry_points]
        self.entry_v = [np.asarray(e, dtype=float) for e in ws.entry_points]
        self.qmin = np.concatenate([r.q_min for r in ws.robots])
        self.qmax = np.concatenate([r.q_max for r in ws.robots])
        self.vmax = np.full(12, preset.q_dot_max)
        self.prev = None

    def step(self, q, t, targets):
        p = self.p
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
            start = tr - self.L[i] * l
            Js = Jt - self.L[i] * Jl[:4]
            arms.append((x, J, Jt, Jr, Jl, tr, r, l, line, start, Js))
        # objective: gamma (beta F1 + (1-beta) F2) + (1-gamma)(G1 + G2), damping with F_i
        H = np.zeros((12, 12))
        f = np.zeros(12)
        w = [p.gamma * p.beta, p.gamma * (1 - p.beta)]
        for i, (_x, _J, Jt, Jr, _Jl, tr, r, _l, _line, _start, _Js) in enumerate(arms):
            sl = slice(6 * i, 6 * i + 6)
            et = vec4(tr) - np.concatenate(([0.0], targets[i].t))
            rv = vec4(r)
            rd = targets[i].r
            er = rv - rd if rv @ rd >= 0 else rv + rd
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
        W = np.zeros((14, 12))
        b = np.zeros(14)
        margin = p.margin_m
        # entry spheres (squared line-to-point distance)
        for i, arm in enumerate(arms):
            W[i, 6 * i : 6 * i + 6] = DQ_Kinematics.line_to_point_distance_jacobian(arm[4], arm[8], self.entry[i])
            D = DQ_Geometry.point_to_line_squared_distance(self.entry[i], arm[8])
            b[i] = p.eta_rcm * ((p.d_safe_rcm_m - margin) ** 2 - D)
        # entry-point lateral speed (vfkit's discrete-time rows, so both QPs are the same)
        k = 2
        for i, arm in enumerate(arms):
            Jl = arm[4]
            lv = vec4(arm[7])[1:]
            a = np.cross(lv, [1.0, 0, 0]) if abs(lv[0]) < 0.9 else np.cross(lv, [0, 1.0, 0])
            u = a / np.linalg.norm(a)
            v = np.cross(lv, u)
            Je = np.cross(self.entry_v[i], Jl[1:4].T).T - Jl[5:8]
            for d in (u, v):
                for sgn in (1.0, -1.0):
                    W[k, 6 * i : 6 * i + 6] = sgn * (d @ Je)
                    b[k] = p.rcm_speed_max_mm_s * 1e-3
                    k += 1
        # shaft-shaft (segments), restricted zone
        Jseg = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
            a1[4], a1[10], a1[2], a1[8], a1[9], a1[5], a2[8], a2[9], a2[5]
        )
        Jseg2 = DQ_Kinematics.line_segment_to_line_segment_distance_jacobian(
            a2[4], a2[10], a2[2], a2[8], a2[9], a2[5], a1[8], a1[9], a1[5]
        )
        Dss = DQ_Geometry.line_segment_to_line_segment_squared_distance(a1[8], a1[9], a1[5], a2[8], a2[9], a2[5])
        W[10, :6], W[10, 6:] = -Jseg.ravel(), -Jseg2.ravel()
        b[10] = p.eta_d * (Dss - (p.r_min_m + margin) ** 2)
        # LVF cylinder
        W[11, :6], W[11, 6:] = J1.ravel(), J2.ravel()
        b[11] = p.eta_d * ((p.r_max_m - margin) ** 2 - Dg)
        # LVF planes: the plane of normal l1 through t1, and t2
        Jpl = DQ_Kinematics.plane_jacobian(a1[1], a1[0], k_)
        plane = a1[7] + E_ * dot(a1[5], a1[7])
        Jp1 = DQ_Kinematics.plane_to_point_distance_jacobian(Jpl, a2[5])
        Jp2 = DQ_Kinematics.point_to_plane_distance_jacobian(a2[2], a2[5], plane)
        s = float(vec4(dot(a2[5] - a1[5], a1[7]))[0])
        W[12, :6], W[12, 6:] = -Jp1.ravel(), -Jp2.ravel()
        b[12] = p.eta_d * (s - (p.d_pi_min_m + margin))
        W[13, :6], W[13, 6:] = Jp1.ravel(), Jp2.ravel()
        b[13] = p.eta_d * ((p.d_pi_max_m - margin) - s)
        ub = np.minimum(self.vmax, p.joint_limit_gain * (self.qmax - q))
        lb = np.maximum(-self.vmax, -p.joint_limit_gain * (q - self.qmin))
        if self.solver == "quadprog":
            I = np.eye(12)
            x = self.qp.solve_quadratic_program(
                H, f, np.vstack((W, I, -I)), np.concatenate((b, ub, -lb)), None, None
            )
            return np.asarray(x)
        scale = 1.0 / np.maximum(np.linalg.norm(W, axis=1), 1e-12)
        x, _, flag, _ = daqp.solve(
            H, f, W * scale[:, None], np.concatenate((ub, b * scale)),
            np.concatenate((lb, np.full(14, -1e30))), np.zeros(26, dtype=np.int32), primal_tol=1e-10,
        )
        return np.asarray(x) if flag > 0 else np.zeros(12)


def master_packets(targets):
    """The packets of the live loop: each cycle a fresh Pose of fresh arrays per arm."""
    return [[Pose(np.array(p.t, dtype=float), np.array(p.r, dtype=float)) for p in tg] for tg in targets]


def supervised_section(make_ctrl, q0, targets, block: int = 100):
    """The compiled step, the supervised cycle (``SafetySupervisor.step(q, now, [packet 1,
    packet 2])``) and the input guard alone inside the same loop (``InputGuard.update``, then
    the compiled step on its targets), each on its own controller along the same trajectory,
    timed per call and interleaved in blocks of ``block`` steps, so that a load change on a
    shared machine hits all three alike. Returns the three arrays of step times."""
    from vfkit.safety import InputGuard, SafetySupervisor

    packets = master_packets(targets)
    n = len(targets)

    def fresh():
        c_comp, c_sup, c_guard = make_ctrl(), make_ctrl(), make_ctrl()
        return (c_comp, SafetySupervisor(c_sup, packets[0]), c_guard, InputGuard(packets[0]),
                [q0.copy(), q0.copy(), q0.copy()])

    def blocks(c_comp, sup, c_guard, guard, qs, stop, times=None):
        for k0 in range(0, stop, block):
            ks = range(k0, min(k0 + block, stop))
            for k in ks:
                t0 = time.perf_counter()
                res = c_comp.step(qs[0], k * DT, targets[k])
                t1 = time.perf_counter()
                qs[0] = qs[0] + DT * res.q_dot
                if times is not None:
                    times[0][k] = t1 - t0
            for k in ks:
                t0 = time.perf_counter()
                out = sup.step(qs[1], k * DT, packets[k])
                t1 = time.perf_counter()
                qs[1] = qs[1] + DT * out.q_dot
                if times is not None:
                    times[1][k] = t1 - t0
            for k in ks:
                t0 = time.perf_counter()
                g = guard.update(k * DT, packets[k])
                t1 = time.perf_counter()
                qs[2] = qs[2] + DT * c_guard.step(qs[2], k * DT, g.targets).q_dot
                if times is not None:
                    times[2][k] = t1 - t0

    blocks(*fresh(), min(n, 1000))  # warm-up (JIT from the cache, daqp workspaces)
    c_comp, sup, c_guard, guard, qs = fresh()
    times = [np.empty(n), np.empty(n), np.empty(n)]
    blocks(c_comp, sup, c_guard, guard, qs, n, times)
    if sup.log.total or guard.log.total:
        raise RuntimeError(f"the supervised benchmark logged events: {dict(sup.log.counts)} {dict(guard.log.counts)}")
    return times


def print_supervised(comp, sup, guard) -> None:
    print("supervised cycle, as the live loop runs it (interleaved in blocks of 100 steps, same trajectory):")
    print(line("compiled step (Controller.step)", comp))
    print(line("supervised (SafetySupervisor.step, 2 pkts)", sup))
    print(line("  of which input guard (InputGuard.update)", guard))
    (mc, pc), (ms, ps) = stats(comp), stats(sup)
    print(f"  supervised / compiled: median {ms / mc:5.2f}x, p99 {ps / pc:5.2f}x  (target <= 2)")


def run_plain(base, q0, targets):
    q = q0.copy()
    tot = np.empty(len(targets))
    for k, tg in enumerate(targets):
        t0 = time.perf_counter()
        x = base.step(q, k * DT, tg)
        tot[k] = time.perf_counter() - t0
        q = q + DT * x
    return tot, q


def run_bare(records):
    fresh = np.empty(len(records))
    sense = np.zeros(records[0][3].shape[0], dtype=np.int32)
    for k, (H, f, A, bu, bl) in enumerate(records):
        t0 = time.perf_counter()
        daqp.solve(H, f, A, bu, bl, sense, primal_tol=1e-10)
        fresh[k] = time.perf_counter() - t0
    model = daqp.Model()
    H, f, A, bu, bl = records[0]
    model.setup(H, f, A, bu, bl, sense)
    s = model.settings
    s["primal_tol"] = 1e-10
    model.settings = s
    reuse = np.empty(len(records))
    for k, (H, f, A, bu, bl) in enumerate(records):
        t0 = time.perf_counter()
        model.update(H=H, f=f, A=A, bupper=bu, blower=bl)
        model.solve()
        reuse[k] = time.perf_counter() - t0
    return fresh, reuse


def run_mink(ws, targets, steps):
    """mink on the two VS050 arms: two frame tasks (tooltip sites), configuration,
    velocity and shaft-shaft collision limits, daqp. Returns step times or None."""
    try:
        import mink
    except ImportError:
        return None
    from vfkit.mjscene import build_scene

    scene = build_scene(ws)
    model = scene.model
    cfg = mink.Configuration(model)
    cfg.update(ws.q0.copy())
    tasks = [
        mink.FrameTask(f"R{i + 1}_tip", "site", position_cost=1.0, orientation_cost=0.03, lm_damping=1e-6)
        for i in range(2)
    ]
    names = [model.joint(j).name for j in range(model.njnt)]
    limits = [
        mink.ConfigurationLimit(model),
        mink.VelocityLimit(model, {n: 1.5 for n in names}),
        mink.CollisionAvoidanceLimit(
            model, geom_pairs=[(["R1_shaft"], ["R2_shaft"])], minimum_distance_from_collisions=0.0035,
            collision_detection_distance=0.02,
        ),
    ]
    tot = np.empty(steps)
    for k in range(steps):
        tg = targets[k]
        for i in range(2):
            tasks[i].set_target(mink.SE3.from_rotation_and_translation(mink.SO3(tg[i].r), tg[i].t))
        t0 = time.perf_counter()
        v = mink.solve_ik(cfg, tasks, DT, solver="daqp", damping=1e-6, limits=limits)
        cfg.integrate_inplace(v, DT)
        tot[k] = time.perf_counter() - t0
    return tot


COMPILE_PROBE = """
import time
t0 = time.perf_counter()
from vfkit.presets import get_preset, make_controller
from vfkit.objectives import Pose
from vfkit.workspace import build_workspace
ws = build_workspace(); c = make_controller(get_preset("A3"), ws)
t1 = time.perf_counter()
st = c.states(ws.q0); tg = [Pose(s.t, s.r) for s in st]
c.step(ws.q0, 0.0, tg)
t2 = time.perf_counter()
ts = []
for k in range(1, 2001):
    a = time.perf_counter(); c.step(ws.q0, k * 1e-3, tg); ts.append(time.perf_counter() - a)
import statistics
print(t1 - t0, t2 - t1, statistics.median(ts[:50]), statistics.median(ts))
"""


def other_arms_section(steps: int, rounds: int = 5):
    """The A3 step on two PSMs and on Panda + VS050 beside the VS050 pair (interleaved rounds,
    same process), and one 7-joint arm's kinematics: the kernel's (``chain_kinematics``)
    against Pinocchio's forward kinematics + frame Jacobian called from Python."""
    from pathlib import Path

    from vfkit.chain import chain_kinematics
    from vfkit.workspace import load_workspace

    ex = Path(__file__).resolve().parent.parent / "examples" / "robots"
    preset = get_preset("A3")
    setups = {"VS050 + VS050": build_workspace()}
    for name, f in (("PSM + PSM", "psm_pair.toml"), ("Panda + VS050", "panda_vs050.toml")):
        setups[name] = load_workspace(ex / f)
    ctrls = {k: make_controller(preset, ws) for k, ws in setups.items()}
    tgts = {k: double_loop_targets(ws, ctrls[k], steps) for k, ws in setups.items()}
    times = {k: [] for k in setups}
    for k in setups:
        run_controller(ctrls[k], setups[k].q0, tgts[k][:300])  # warm-up
    for _ in range(rounds):  # interleaved, so that load changes hit every set-up alike
        for k in setups:
            ctrls[k].reset()
            times[k].append(run_controller(ctrls[k], setups[k].q0, tgts[k]))
    arms = {k: np.concatenate(v) for k, v in times.items()}
    # one Panda's kinematics: the kernel's compiled chain vs Pinocchio from Python
    import pinocchio as pin

    panda = setups["Panda + VS050"].robots[0]
    ch = panda.chain
    model = pin.buildModelFromUrdf(str(ex / "panda.urdf"))
    model = pin.buildReducedModel(
        model, [model.getJointId(f"panda_finger_joint{i}") for i in (1, 2)], pin.neutral(model)
    )
    data = model.createData()
    fid = model.getFrameId("panda_link8")
    rng = np.random.default_rng(0)
    qs = rng.uniform(ch.q_min, ch.q_max, size=(steps, ch.n))
    packed = ch.packed()
    S = np.zeros(20 + 13 * ch.n)
    work = np.zeros((ch.n + 4, 8))
    base = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    chain_kinematics(packed, ch.n, base, 0.25, qs[0], S, work)
    t_k = np.empty(steps)
    t_p = np.empty(steps)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for i in range(steps):
        q = qs[i]
        a = time.perf_counter()
        chain_kinematics(packed, ch.n, base, 0.25, q, S, work)
        b = time.perf_counter()
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.computeFrameJacobian(model, data, q, fid, frame)
        c = time.perf_counter()
        t_k[i], t_p[i] = b - a, c - b
    return arms, (t_k, t_p)


def print_other_arms(arms, kin) -> None:
    print("\nother arms (examples/robots), A3 double loop, interleaved rounds:")
    base = stats(arms["VS050 + VS050"])[0]
    for k, v in arms.items():
        m, p = stats(v)
        print(f"  {k:<16} median {m:7.1f} us, p99 {p:7.1f} us   ({m / base:4.2f}x the VS050 pair)")
    t_k, t_p = kin
    mk, pk = stats(t_k)
    mp, pp = stats(t_p)
    print(f"  one Panda's tool-frame kinematics (pose + Jacobians): vfkit kernel chain {mk:.2f} us "
          f"(p99 {pk:.2f}), Pinocchio forwardKinematics + updateFramePlacements + computeFrameJacobian "
          f"from Python {mp:.2f} us (p99 {pp:.2f}): ratio {mp / mk:.1f}x (target >= 1)")


def compile_times():
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        out = []
        for _ in ("cold", "warm"):
            r = subprocess.run([sys.executable, "-c", COMPILE_PROBE], env=env, capture_output=True, text=True, check=True)
            out.append([float(x) for x in r.stdout.split()])
    return out


def stats(a):
    a = np.asarray(a) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def line(name, a):
    m, p = stats(a)
    return f"  {name:<44} median {m:8.1f} us   p99 {p:8.1f} us"


def conditions(ctrl) -> str:
    """What the compiled step's time depends on, measured in this process: the load of the
    machine (1-minute load average), whether this process compiled the kernel or loaded it
    from numba's cache, and whether the step calls daqp's C entry point."""
    from vfkit import kernel as kn

    st = kn.step_solve_entry2.stats
    compiled = "compiled in this process" if st.cache_misses else "loaded from numba's cache"
    return (f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; kernel {compiled}; "
            f"daqp C entry point {'yes' if ctrl.fused else 'no (daqp.Model)'}")


def compiled_rounds(ctrl, q0, targets, rounds: int = 5):
    """The compiled step over ``rounds`` passes of the double loop: all step times, and each
    pass's median (their spread shows how steady the machine was)."""
    runs = []
    for _ in range(rounds):
        ctrl.reset()
        runs.append(run_controller(ctrl, q0, targets))
    return np.concatenate(runs), [float(np.median(r)) * 1e6 for r in runs]


def bumpy_torus(nu: int = 250, nv: int = 200, R: float = 0.03, r: float = 0.012):
    """A closed torus of 2 nu nv triangles (100,000 by default) with bumps: convex, concave
    and saddle features everywhere. (V, F)."""
    u = np.arange(nu) * 2 * np.pi / nu
    v = np.arange(nv) * 2 * np.pi / nv
    U, W = np.meshgrid(u, v, indexing="ij")
    rr = r * (1 + 0.08 * np.sin(7 * U) * np.sin(5 * W))
    V = np.stack([(R + rr * np.cos(W)) * np.cos(U), (R + rr * np.cos(W)) * np.sin(U), rr * np.sin(W)], -1)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V.reshape(-1, 3), F


def mesh_section(ws, steps: int = 2000):
    """Issue 17: the mesh keep-out's query and rows (one numba call per constraint and step,
    ``mesh_step``, timed around the call) on the thorax mesh (1280 faces, influence 10 mm)
    and on a bumpy 100,000-face torus (convex, concave and saddle features; influence 10 mm,
    then 4 mm), at random points within the influence distance of the surface (each query
    somewhere else: cold caches) and along a tool sliding 0.1 mm a step 1 to 8 mm over it;
    wall-clock and CPU time (the machine may be shared), boxes (4-wide nodes and leaves)
    opened and faces measured; then the A3 step with the thorax on both tooltips (A3_ANATOMY, and with a 30 mm
    influence so that rows are filled) beside the A3 step. Returns printable lines."""
    from vfkit.constraints import mesh as mk
    from vfkit.constraints.mesh import MeshKeepOut, TriMesh, thorax_mesh

    rng = np.random.default_rng(17)
    out = []
    t0 = time.perf_counter()
    big = TriMesh(*bumpy_torus(), "bumpy torus", "outside")
    build_s = time.perf_counter() - t0
    cases = ((thorax_mesh(ws), "thorax, 1280 faces", 0.01), (big, f"bumpy torus, {big.n_faces} faces", 0.01),
             (big, f"bumpy torus, {big.n_faces} faces, influence 4 mm", 0.004))
    for mesh, label, influence in cases:
        con = MeshKeepOut(file="thorax", arm=1, d_safe_m=0.003, influence_m=influence, max_rows=8)
        con._mesh = mesh
        fm, im, dims, prm, fw, iw, _, C0, z0 = con._buffers()
        k = len(con.labels)
        C, w, v, rate = np.zeros((k, 26)), np.zeros(k), np.zeros(k), np.zeros(k)
        f = rng.integers(mesh.n_faces, size=steps)
        rand = mesh.V[mesh.F[f]].mean(axis=1) + rng.uniform(0.001, 0.8 * influence, size=(steps, 1)) * mesh.N[f]
        # a tool sliding over the surface: 0.1 mm a step at 0.4 influence off it (held at that
        # height over the nearest vertex along its normal)
        from scipy.spatial import cKDTree

        tree, h = cKDTree(mesh.V), 0.4 * influence
        p = mesh.V[mesh.F[int(f[0]), 0]] + h * mesh.vertex_normal[mesh.F[int(f[0]), 0]]
        dirn, walk = rng.normal(size=3), []
        for _ in range(steps):
            vi = int(tree.query(p)[1])
            nv = mesh.vertex_normal[vi]
            dirn += 0.3 * rng.normal(size=3)
            dirn -= (dirn @ nv) * nv
            dirn /= np.linalg.norm(dirn)
            p = p + 1e-4 * dirn
            p = p - ((p - mesh.V[vi]) @ nv - h) * nv
            walk.append(p.copy())
        for kind, pts in (("random points", rand), ("sliding tool", np.array(walk))):
            wall, cpu, boxes, faces, nrows = np.empty(steps), np.empty(steps), 0, 0, 0
            dims[mk.D_UPDATE] = 1
            for i, x in enumerate(pts):
                prm[mk.P_X : mk.P_X + 3] = x
                c0, t1 = time.thread_time(), time.perf_counter()
                mk.mesh_step(fm, im, dims, prm, fw, iw, C, w, v, rate)
                wall[i], cpu[i] = time.perf_counter() - t1, time.thread_time() - c0
                boxes += int(dims[mk.D_BOXES])
                faces += int(dims[mk.D_FACES])
                nrows += int((np.abs(C).sum(axis=1) > 0).sum())
            out.append(line(f"query + rows, {label}, {kind}", wall)
                       + f"  cpu median {np.median(cpu) * 1e6:.1f} p99 {np.percentile(cpu, 99) * 1e6:.1f} us;"
                       + f" {boxes / steps:.0f} boxes, {faces / steps:.0f} faces, {nrows / steps:.1f} rows")
    out.append(f"  (the {big.n_faces}-face mesh loads and checks in {build_s:.1f} s)")
    # the A3 step with and without the mesh rows: three rounds, interleaved (a shared machine)
    ctrls = {}
    for name, extra in (("A3", None), ("A3_ANATOMY", None), ("A3 + thorax, influence 30 mm", 0.03)):
        if extra is None:
            ctrl = make_controller(get_preset(name), ws)
        else:
            cons = [MeshKeepOut(file="thorax", arm=a, d_safe_m=0.003, influence_m=extra, eta=20.0, max_rows=6,
                                workspace=ws) for a in (0, 1)]
            ctrl = make_controller(get_preset("A3"), ws, extra_constraints=cons)
        targets = double_loop_targets(ws, ctrl, steps)
        run_controller(ctrl, ws.q0, targets[:200])
        ctrls[name] = (ctrl, targets, [])
    for _ in range(3):
        for ctrl, targets, runs in ctrls.values():
            ctrl.reset()
            runs.append(run_controller(ctrl, ws.q0, targets))
    base = float(np.median([np.median(r) for r in ctrls["A3"][2]]))
    for name, (ctrl, _, runs) in ctrls.items():
        med = float(np.median([np.median(r) for r in runs]))
        out.append(line(f"step, {name}", np.concatenate(runs))
                   + f"  (median of 3 rounds {med * 1e6:.1f} us, {med / base:.2f}x A3; "
                   + f"{'fused compiled step' if getattr(ctrl, 'fused', False) else 'not fused'})")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=10000, help="steps of the double loop (default 10000)")
    ap.add_argument("--baseline-steps", type=int, default=3000, help="steps for the slow baselines (default 3000)")
    ap.add_argument("--cpu", type=int, default=None, help="pin this process to one CPU (default: not pinned)")
    ap.add_argument("--skip-compile", action="store_true", help="do not measure the compile times")
    ap.add_argument("--arms-only", action="store_true",
                    help="only the other arms' A3 steps and the 7-joint kinematics against Pinocchio (quick)")
    ap.add_argument("--supervised-only", action="store_true",
                    help="only the compiled step beside the supervised cycle (quick)")
    ap.add_argument("--mesh-only", action="store_true",
                    help="only the mesh keep-out's query and the A3 step with it (issue 17; quick)")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    ws = build_workspace()
    if args.mesh_only:
        print(f"mesh keep-out (issue 17), {min(args.steps, 2000)} samples each; load average "
              f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
        print("\n".join(mesh_section(ws, min(args.steps, 2000))))
        return
    preset = get_preset("A3")
    ctrl = make_controller(preset, ws)
    ref = Controller(
        robots=ctrl.robots, constraints=ctrl.constraints, objectives=ctrl.objectives,
        joint_limits=ctrl.joint_limits, backend="reference",
    )
    targets = double_loop_targets(ws, ctrl, args.steps)
    nb = min(args.baseline_steps, args.steps)
    run_controller(ctrl, ws.q0, targets[:1000])  # warm-up (JIT from the cache, daqp workspace)
    supervised = supervised_section(lambda: make_controller(preset, ws), ws.q0, targets)
    if args.arms_only:
        print_other_arms(*other_arms_section(min(args.steps, 3000)))
        return
    if args.supervised_only:
        pin = f"pinned to CPU {args.cpu}" if args.cpu is not None else "not pinned"
        print(f"A3 double loop, dt = 1 ms: {args.steps} steps, {pin}")
        print_supervised(*supervised)
        return
    comp, round_medians = compiled_rounds(ctrl, ws.q0, targets[: max(1000, args.steps // 5)])
    records: list = []  # the QPs the compiled step solved, for the bare-solve replay (untimed pass)
    ctrl.reset()
    run_controller(ctrl, ws.q0, targets, record=records)
    refs = run_controller(ref, ws.q0, targets[:nb])
    plain_daqp, q_plain = run_plain(PlainDQ(ws, preset, "daqp"), ws.q0, targets[:nb])
    plain_qp, _ = run_plain(PlainDQ(ws, preset, "quadprog"), ws.q0, targets[:nb])
    fresh, reuse = run_bare(records)
    mink_t = run_mink(ws, targets, nb)
    # same QP? the plain daqp implementation ends where the compiled controller does
    q_c = ws.q0.copy()
    ctrl.reset()
    for k, tg in enumerate(targets[:nb]):
        q_c = q_c + DT * ctrl.step(q_c, k * DT, tg).q_dot
    print(f"A3 double loop, dt = 1 ms: {args.steps} steps (slow baselines {nb}), "
          f"{ctrl.m} rows + {ctrl.n} bounds; pinned to CPU {args.cpu}" if args.cpu is not None else
          f"A3 double loop, dt = 1 ms: {args.steps} steps (slow baselines {nb}), {ctrl.m} rows + {ctrl.n} bounds")
    print(f"  conditions: {conditions(ctrl)}")
    print(line("vfkit compiled (Controller.step)", comp))
    print(f"    (5 passes of {max(1000, args.steps // 5)} steps, their medians: "
          f"{', '.join(f'{m:.1f}' for m in round_medians)} us)")
    print(line("vfkit reference (backend='reference')", refs))
    print(line("plain dqrobotics + daqp.solve", plain_daqp))
    print(line("plain dqrobotics + DQ_QuadprogSolver", plain_qp))
    print(line("bare daqp.solve of the same QPs (replayed)", fresh))
    print(line("bare daqp.Model update+solve (replayed)", reuse))
    if mink_t is not None:
        print(line("mink 2 frame tasks + limits, daqp", mink_t))
    else:
        print("  mink: not installed (pip install mink) - skipped")
    mc = stats(comp)[0]
    print("ratios (medians):")
    print(f"  plain dqrobotics + daqp / compiled      {stats(plain_daqp)[0] / mc:6.2f}x  (target >= 5)")
    print(f"  plain dqrobotics + quadprog / compiled  {stats(plain_qp)[0] / mc:6.2f}x")
    print(f"  reference / compiled                    {stats(refs)[0] / mc:6.2f}x")
    print(f"  compiled / bare daqp.solve              {mc / stats(fresh)[0]:6.2f}x  (target <= 3)")
    print(f"  compiled / bare Model update+solve      {mc / stats(reuse)[0]:6.2f}x")
    if mink_t is not None:
        print(f"  mink / compiled                         {stats(mink_t)[0] / mc:6.2f}x  (target >= 3)")
    print(f"  |q_plain - q_compiled| after {nb} steps: {np.max(np.abs(q_plain - q_c)):.2e} rad (same QP)")
    print()
    print_supervised(*supervised)
    print_other_arms(*other_arms_section(min(args.steps, 3000)))
    print("\nstep time as VFI rows are added (entry-sphere rows on R1, compiled):")
    xs, ys = [], []
    for extra in (0, 10, 50, 100, 200):
        more = []
        for k in range(extra):
            con = EntrySphere(arm=0, center=ws.entry_points[0], radius_m=0.0025 + 1e-4 * (k + 1), eta=30.0)
            con.name = f"extra.{k}"
            more.append(con)
        c2 = Controller(
            robots=ctrl.robots, constraints=list(ctrl.constraints) + more, objectives=ctrl.objectives,
            joint_limits=ctrl.joint_limits,
        )
        run_controller(c2, ws.q0, targets[:300])
        r = run_controller(c2, ws.q0, targets[:3000])
        m, p = stats(r)
        xs.append(c2.m)
        ys.append(m)
        print(f"  +{extra:<4d} rows ({c2.m:3d} total): median {m:7.1f} us, p99 {p:7.1f} us")
    slope = np.polyfit(xs, ys, 1)[0]
    print(f"  fitted cost per extra row: {slope:.3f} us (target <= 0.5)")
    if not args.skip_compile:
        (imp_c, first_c, early_c, med_c), (imp_w, first_w, early_w, med_w) = compile_times()
        print("\ncompile cost (fresh processes, NUMBA_CACHE_DIR empty then filled):")
        print(f"  cold cache: import+set-up {imp_c:.2f} s, first step {first_c:.2f} s (compiles), "
              f"then median {early_c * 1e6:.1f} us over the next 50 steps, {med_c * 1e6:.1f} us over 2000")
        print(f"  warm cache: import+set-up {imp_w:.2f} s, first step {first_w:.2f} s (loads), "
              f"then median {early_w * 1e6:.1f} us over the next 50 steps, {med_w * 1e6:.1f} us over 2000")


if __name__ == "__main__":
    main()
