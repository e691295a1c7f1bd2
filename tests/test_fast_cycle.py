"""The live cycle's compiled path (``TeleopCycle.run``, ``vfkit.teleop.fastcycle``) against its
oracle, the Python path (``TeleopCycle.step`` and ``forces``): the same inputs (randomised
master motions, clutches, a NaN pose, a jump, a silent master and its return, a joint state
with NaN, a q_dot over the speed limits) give the same commands, forces, guard state, mapping
targets and events, bit for bit, and most cycles take the compiled path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vfkit.presets import get_preset
from vfkit.teleop.cycle import TeleopCycle


def _guard_state(tele):
    """As text: repr gives every float's bits (NaN included, and the sign of a zero)."""
    g = tele.sup.guard
    return repr((
        [(a.target.t.tolist(), a.target.r.tolist(), a.last_packet_s, a.timed_out) for a in g._arms],
        g._scale, g._last_time, tele.sup.steps, tele.sup.safe_stops, tele.ctrl._step_index,
        [(e.time_s, e.arm, e.reason, e.detail) for e in g.log.events], dict(g.log.counts),
    ))


def _mapping_state(tele):
    return repr([
        (m.target_position.tolist(), m.target_rotation.tolist(), m.master_anchor_p.tolist(),
         m.slave_anchor_p.tolist(), m._clutched)
        for m in tele.mappings
    ])


def _rot(rng, angle):
    ax = rng.normal(size=3)
    ax /= math.sqrt(float(ax[0] ** 2 + ax[1] ** 2 + ax[2] ** 2))
    h = 0.5 * angle
    return np.array([math.cos(h), *(math.sin(h) * ax)])


def _qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


@pytest.mark.parametrize("preset_name,seed", [("A3", 0), ("B1", 1)])
def test_the_compiled_cycle_gives_the_python_paths_bits(workspace, preset_name, seed):
    ws, preset = workspace, get_preset(preset_name)
    py = TeleopCycle(ws=ws, preset=preset, supervised=True)
    fa = TeleopCycle(ws=ws, preset=preset, supervised=True)
    rng = np.random.default_rng(seed)
    dt = 1e-3
    n_steps = 1500
    q = ws.q0.copy()
    pos = [np.array(d.position, dtype=float) for d in py.masters]
    ori = [np.array(d.orientation, dtype=float) for d in py.masters]
    vel = [np.zeros(3), np.zeros(3)]
    clutch = [False, False]
    fast_steps = 0
    for k in range(n_steps):
        t = k * dt
        fresh = [True, True]
        for i in range(2):  # a hand's random walk (mm a step, a few mrad)
            step = rng.normal(scale=2e-4, size=3)
            pos[i] = pos[i] + step
            vel[i] = step / dt
            ori[i] = _qmul(_rot(rng, rng.normal(scale=3e-3)), ori[i])
            ori[i] /= math.sqrt(float(ori[i] @ ori[i]))
        if 200 <= k < 260:
            clutch[0] = True  # master 1 clutched while it moves, then released
        elif k == 260:
            clutch[0] = False
        if k == 400:
            pos[1] = pos[1] + np.array([0.05, 0.0, 0.0])  # a jump (rejected), held there a while
        if k == 410:
            pos[1] = pos[1] - np.array([0.05, 0.0, 0.0])
        if k == 430:
            saved = pos[1].copy()
            pos[1] = pos[1] * math.nan  # a NaN pose (rejected)
        if k == 431:
            pos[1] = saved
        if 600 <= k < 700:
            fresh[1] = False  # master 2 silent for 100 ms: a timeout, both arms stop, then resume
        if 800 <= k < 900 and k % 3:
            fresh[0] = False  # master 1 sends every third cycle (held within the timeout)
        if 1000 <= k < 1005:
            fresh = [False, False]
        for tele in (py, fa):
            for i, d in enumerate(tele.masters):
                d.clutch = clutch[i]
                if tele is fa and k % 7:  # in place (as the live loops write), or new arrays
                    d.position[:], d.orientation[:], d.velocity[:] = pos[i], ori[i], vel[i]
                else:
                    d.position, d.orientation, d.velocity = pos[i].copy(), ori[i].copy(), vel[i].copy()
        q_step = q.copy()
        if k == 1100:
            q_step[3] = math.nan  # a joint state with NaN: a safe stop before the controller
        if k == 1300:  # a joint far past its limit: the QP's bounds cross (not solved, a safe stop)
            q_step[0] = ws.robots[0].q_max[0] + 0.5
        if k == 1200:  # a q_dot over the speed limits (the bound made tiny for one step)
            bounds = [tele.sup._q_dot_bound.copy() for tele in (py, fa)]
            for tele in (py, fa):
                tele.sup._q_dot_bound = np.full_like(bounds[0], 1e-9)
        a = py.step(q_step, t, fresh)
        fa_out = fa.run(q_step, t, fresh)
        if k == 1200:
            for tele, b in zip((py, fa), bounds):
                tele.sup._q_dot_bound = b
        fa_states = fa.states
        if fa_out is None:
            fast_steps += 1
            q_dot_f, status_f = fa.fast.q_dot.copy(), "optimal"
            forces_f = [f.copy() for f in fa.fast.forces]
            assert fa_states is fa.fast.states
        else:
            q_dot_f, status_f = fa_out.q_dot, fa_out.status
            forces_f = list(fa.forces()) if fa_out.result is not None else None
        forces_p = list(py.forces()) if a.result is not None else None
        assert status_f == a.status, k
        if k == 1300:
            assert a.status != "optimal", a.status
        assert np.array_equal(q_dot_f, a.q_dot), k
        if forces_p is not None:
            assert forces_f is not None, k
            assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(forces_f, forces_p)), k
            assert np.array_equal(fa_states[0].t, a.states[0].t) and np.array_equal(fa_states[1].K, a.states[1].K)
        assert _guard_state(fa) == _guard_state(py), k
        assert _mapping_state(fa) == _mapping_state(py), k
        if a.result is not None:
            assert fa.forces() is not None
        q = q + dt * a.q_dot
    counts = dict(py.sup.counts)
    for reason in ("position_jump", "non_finite", "master_timeout", "master_resumed", "resync",
                   "non_finite_state", "velocity_limit", "solver_fault"):
        assert counts.get(reason, 0) >= 1, (reason, counts)
    assert fast_steps > 0.8 * n_steps, fast_steps


def test_the_compiled_cycles_result_is_the_controllers(workspace):
    """``fast.result()`` is the ControlResult ``Controller.step`` gives (its diagnostics too)."""
    ws, preset = workspace, get_preset("A3")
    py = TeleopCycle(ws=ws, preset=preset, supervised=True)
    fa = TeleopCycle(ws=ws, preset=preset, supervised=True)
    q = ws.q0.copy()
    for k in range(20):
        for tele in (py, fa):
            tele.masters[1].position[:] = tele.masters[1].position + np.array([1e-4, 0.0, 0.0])
        a = py.step(q, k * 1e-3)
        assert fa.run(q, k * 1e-3) is None
        res = fa.fast.result(copy=True)
        for f in ("status", "active", "iterations", "message", "relaxed", "t"):
            assert getattr(res, f) == getattr(a.result, f), f
        assert np.array_equal(res.q_dot, a.result.q_dot)
        used = 2 * fa.ctrl.buffers.ns + fa.ctrl.m  # the arm states, then the row distances (the rest unused)
        assert np.array_equal(res.step_buffer.reshape(-1)[:used], a.result.step_buffer.reshape(-1)[:used])
        assert res.diagnostics() == a.result.diagnostics()
        q = q + 1e-3 * a.q_dot


def test_the_live_cycle_commands_what_the_simulated_one_does(workspace):
    """The same master motions through the simulated trial's cycle (``TeleopCycle.step``
    unsupervised, the Python path the compiled trial is tested against) and through the live
    one (``run``, supervised, compiled): the same status every step and the same q_dot and
    forces to round-off; not bit for bit, because the guard hands the controller each target
    quaternion normalised once more (``InputGuard``: r / |r| of the already unit r)."""
    ws, preset = workspace, get_preset("A3")
    sim = TeleopCycle(ws=ws, preset=preset)
    live = TeleopCycle(ws=ws, preset=preset, supervised=True)
    rng = np.random.default_rng(3)
    q = ws.q0.copy()
    worst = worst_f = 0.0
    for k in range(300):
        for i in range(2):
            step = rng.normal(scale=2e-4, size=3)
            live.masters[i].position[:] = live.masters[i].position + step
            live.masters[i].velocity[:] = step / 1e-3
            sim.masters[i].position = live.masters[i].position.copy()
            sim.masters[i].velocity = step / 1e-3
        a = sim.step(q, k * 1e-3)
        assert live.run(q, k * 1e-3) is None, k  # the compiled cycle every step
        assert a.status == "optimal"
        worst = max(worst, float(np.abs(a.q_dot - live.fast.q_dot).max()))
        worst_f = max(worst_f, max(float(np.abs(x - y).max()) for x, y in zip(sim.forces(), live.fast.forces)))
        q = q + 1e-3 * a.q_dot
    assert worst < 1e-12 and worst_f < 1e-9, (worst, worst_f)
