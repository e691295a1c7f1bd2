"""The servo between a commanded joint state and the arm's measured one, and what the
controller must assume about it (docs/controller.md, "On a real arm").

A ``ServoModel`` is one arm's servo: a transport delay, a first- or second-order lag of a
bandwidth, velocity and acceleration limits on the arm's motion, and the measurement's
quantization and bounded noise. ``ServoArm`` runs the models of all arms on the command
stream, one compiled call per control step (``servo_step``): the simulator, the compiled
trial, ``vfkit stress`` and ``vfkit ros2 fake-robot`` use it, and the controller's follow
check runs the same model (noise-free) to predict where the arm should be.

``ServoModel.bound`` is the guarantee's input: with the command's acceleration limited to
``a_cmd`` and its speed to ``v_cmd``, the noise-free arm is, joint by joint, within
``lag_rad`` of the commanded path delayed by ``delay_eq_s`` (the impulse response's first
moment), and ``margin_rad`` adds the quantization, the noise and the follow tolerance.
The controller turns it into a margin on every distance row (``Controller.set_servo``),
refuses a model whose margin is beyond ``MAX_MARGIN_RAD`` (``check_bound``), clamps the
joint speed so that a stop braking within the servo's own acceleration keeps every row
(``braking_speed``), and stops by braking (``stop_q_dot``, ``brake_command``), never by a
velocity step; ``limit_command`` keeps a supervisor's output within that acceleration, and
``CommandFollow`` is the same rule for a live loop (docs/controller.md, "On a real arm").

This module sits below the presets and the workspace (they read ``[workspace.R*.servo]``
tables with it) and imports nothing above the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numba import njit

from vfkit.errors import ConfigError, did_you_mean

#: lag orders: 0 none (a pure delay), 1 first order (time constant 1/(2 pi B)), 2 second
#: order (natural frequency 2 pi B, damping ratio zeta)
ORDERS = (0, 1, 2)


@dataclass(frozen=True)
class ServoModel:
    """One arm's servo (SI inside; the TOML table's fields carry their units in their names).

    ``v_max``/``a_max`` (rad/s, rad/s^2; 0: none) limit the arm's own joint motion;
    ``quantum_rad`` is the measurement's resolution and ``noise_rad`` the bound of its
    uniform noise; ``follow_tol_rad`` is how far the measured arm may leave the model's
    prediction (beyond quantization and noise) before the controller stops it. ``a_cmd``
    (rad/s^2, 0: from ``a_max``, else ``DEFAULT_A_CMD``) is the command's acceleration limit.
    """

    name: str = "ideal"
    delay_s: float = 0.0
    order: int = 0
    bandwidth_hz: float = 0.0
    zeta: float = 1.0
    v_max: float = 0.0
    a_max: float = 0.0
    quantum_rad: float = 0.0
    noise_rad: float = 0.0
    follow_tol_rad: float = 5e-5
    a_cmd: float = 0.0
    seed: int = 0
    #: the rows are built from "commanded" (the command stream: the guarantee) or
    #: "measured" (the joint states as read: vfkit before servo models, for comparison)
    rows: str = "commanded"
    #: where the numbers come from (a document, or "assumed")
    source: str = "assumed"

    def __post_init__(self) -> None:
        w = f"servo.{self.name}"
        for f in ("delay_s", "bandwidth_hz", "v_max", "a_max", "quantum_rad", "noise_rad", "follow_tol_rad",
                  "a_cmd"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{w}.{f}", v, "a finite number >= 0")
        if self.delay_s > 0.2:
            raise ConfigError(f"{w}.delay_s", self.delay_s, "a delay of at most 0.2 s")
        if self.order not in ORDERS:
            raise ConfigError(f"{w}.order", self.order, "0 (no lag), 1 (first order) or 2 (second order)")
        if self.order and not 0.1 <= self.bandwidth_hz <= 150.0:
            raise ConfigError(f"{w}.bandwidth_hz", self.bandwidth_hz, "0.1 to 150 Hz with a lag (order 1, 2)")
        if not (isinstance(self.zeta, (int, float)) and 0.3 <= self.zeta <= 3.0):
            raise ConfigError(f"{w}.zeta", self.zeta, "a damping ratio from 0.3 to 3")
        if self.rows not in ("commanded", "measured"):
            raise ConfigError(f"{w}.rows", self.rows, '"commanded" or "measured"')

    @property
    def is_ideal(self) -> bool:
        """No delay, no lag, no limits, exact measurement: the arm is the command."""
        return (
            self.delay_s == 0.0 and self.order == 0 and self.v_max == 0.0 and self.a_max == 0.0
            and self.quantum_rad == 0.0 and self.noise_rad == 0.0
        )

    def delay_steps(self, dt: float) -> int:
        """The delay in whole control steps (rounded)."""
        return int(round(self.delay_s / dt))

    def params(self, dt: float) -> np.ndarray:
        """The compiled step's parameter row (``SP_*``)."""
        p = np.zeros(N_SP)
        p[SP_DELAY] = self.delay_steps(dt)
        p[SP_ORDER] = self.order
        if self.order == 1:
            p[SP_A] = 1.0 - math.exp(-dt / (1.0 / (2.0 * math.pi * self.bandwidth_hz)))
        elif self.order == 2:
            p[SP_A] = 2.0 * math.pi * self.bandwidth_hz
        p[SP_ZETA] = self.zeta
        p[SP_VMAX], p[SP_AMAX] = self.v_max, self.a_max
        p[SP_QUANT], p[SP_NOISE] = self.quantum_rad, self.noise_rad
        p[SP_DT] = dt
        return p

    def impulse(self, dt: float, *, tail: float = 1e-12) -> np.ndarray:
        """The discrete impulse response of the linear part (no limits, no quantization),
        from step 0 until it has decayed below ``tail`` (its sum is the DC gain, 1)."""
        nd = self.delay_steps(dt)
        par = self.params(dt)[None, :].copy()
        par[0, SP_VMAX] = par[0, SP_AMAX] = par[0, SP_QUANT] = par[0, SP_NOISE] = 0.0
        arm = ServoArm.from_params(par, np.zeros(1), ring=nd + 1)
        out = []
        q = np.zeros(1)
        for k in range(200000):
            q[0] = 1.0 if k == 0 else 0.0
            y = arm.step(q)
            out.append(float(y[0]))
            if k > nd + 10 and abs(out[-1]) < tail and abs(arm.state[0, ST_YD]) * dt < tail:
                break
        return np.array(out)

    def bound(self, dt: float) -> ServoBound:
        """The tracking bound of this model under its command limits (docs/controller.md)."""
        k = self.impulse(dt)
        s = np.arange(len(k)) * dt
        t1 = float((k * s).sum())
        ak = np.abs(k)
        gain_abs = float(ak.sum())
        dev = np.abs(s - t1)
        sigma2 = float((ak * (dev * dev + dt * dev)).sum())
        a_cmd = self.a_cmd or (self.a_max / gain_abs if self.a_max else DEFAULT_A_CMD)
        v_cmd = self.v_max / gain_abs if self.v_max else math.inf
        if self.a_max:
            a_cmd = min(a_cmd, self.a_max / gain_abs)
        lag = 0.5 * a_cmd * sigma2
        meas = 0.5 * self.quantum_rad + self.noise_rad
        return ServoBound(
            delay_eq_s=t1, sigma2_s2=sigma2, gain_abs=gain_abs, a_cmd=a_cmd, v_cmd=v_cmd, lag_rad=lag,
            margin_rad=lag + meas + self.follow_tol_rad, follow_rad=meas + self.follow_tol_rad,
        )


#: the command's acceleration limit when the servo states none (rad/s^2)
DEFAULT_A_CMD = 5.0
#: the braking condition's safety factor: the joint speed is clamped to
#: (a_max/sum|k|) / (BRAKE_FACTOR eta_max), so that braking every joint in proportion at the
#: servo's own acceleration slows every row's approach faster than its gain (docs/controller.md)
BRAKE_FACTOR = 2.0


#: the largest per-joint margin (rad) the guarantee is stated for: the lag bound, half the
#: quantum, the noise and the follow tolerance (``ServoBound.margin_rad``); ``set_servo``
#: refuses a model beyond it (docs/controller.md, "On a real arm": the first-order margin
#: holds, tested by ``vfkit stress``, up to here; beyond, the fixtures' own curvature over
#: the margin is no longer small)
MAX_MARGIN_RAD = 2e-3


def check_bound(arm: int, model: ServoModel, bound: ServoBound, dt: float) -> None:
    """ConfigError when ``model``'s margin is beyond ``MAX_MARGIN_RAD``, naming the field of
    ``[workspace.R<arm>.servo]`` to change and the value that brings it within: the command
    acceleration ``a_cmd_rad_s2`` (the lag term is a_cmd/2 sum|k| ((s - T)^2 + dt |s - T|)),
    or, when the measurement alone is too large, ``noise_rad``."""
    if bound.margin_rad <= MAX_MARGIN_RAD:
        return
    where = f"workspace.R{arm + 1}.servo"
    fixed = bound.margin_rad - bound.lag_rad
    if fixed >= MAX_MARGIN_RAD:
        raise ConfigError(
            f"{where}.noise_rad", model.noise_rad,
            f"a measurement (quantum/2 + noise + follow_tol = {fixed * 1e3:.3g} mrad) within the servo "
            f"mode's largest margin, {MAX_MARGIN_RAD * 1e3:g} mrad per joint "
            "(docs/controller.md, 'On a real arm')",
        )
    a_ok = 2.0 * (MAX_MARGIN_RAD - fixed) / bound.sigma2_s2
    hint = ""
    if model.order:
        lo, hi = model.bandwidth_hz, 60.0  # (a 1 ms semi-implicit Euler step: well below 1/(2 pi dt))
        if replace(model, bandwidth_hz=hi).bound(dt).margin_rad <= MAX_MARGIN_RAD:
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                over = replace(model, bandwidth_hz=mid).bound(dt).margin_rad > MAX_MARGIN_RAD
                lo, hi = (mid, hi) if over else (lo, mid)
            hint = f", or a servo of at least {hi:.3g} Hz (bandwidth_hz) at this a_cmd"
    raise ConfigError(
        f"{where}.a_cmd_rad_s2", round(bound.a_cmd, 6),
        f"at most {a_ok:.4g} rad/s^2 for the servo {model.name!r} ({model.bandwidth_hz:g} Hz, order "
        f"{model.order}): its lag margin a_cmd/2 sum|k|((s - T)^2 + dt|s - T|) plus quantum/2, noise and "
        f"follow_tol is {bound.margin_rad * 1e3:.3g} mrad per joint, beyond the servo mode's largest, "
        f"{MAX_MARGIN_RAD * 1e3:g} mrad{hint} (docs/controller.md, 'On a real arm')",
    )


def braking_speed(model: ServoModel, bound: ServoBound, eta_max: float) -> float:
    """The joint speed (rad/s) below which a stop braking in proportion within the servo's
    own acceleration a_max/sum|k| keeps every row of gain <= eta_max (inf: no a_max)."""
    if not model.a_max or eta_max <= 0.0:
        return math.inf
    return model.a_max / bound.gain_abs / (BRAKE_FACTOR * eta_max)


def braking_speed_clamp(
    jl: Any, models: Any, bounds: Any, cols: Any, gains: np.ndarray
) -> list[str]:
    """Clamp the joint speed limits ``jl.q_dot_max`` of each arm to ``braking_speed`` with
    the largest row gain (``gains``) or the joint limits' own; the notes that say so."""
    eta_max = max(float(gains.max()) if len(gains) else 0.0, float(jl.eta))
    notes = []
    for arm, (m, bd, c) in enumerate(zip(models, bounds, cols)):
        v = braking_speed(m, bd, eta_max)
        if float(jl.q_dot_max[c].max()) > v:
            notes.append(
                f"R{arm + 1}: q_dot_max {float(jl.q_dot_max[c].max()):g} rad/s clamped to {v:.4g} rad/s "
                f"(a stop braking at the servo {m.name!r}'s a_max {m.a_max:g} rad/s^2 over the lag's gain "
                f"{bd.gain_abs:.4g} must slow the rows faster than their largest gain {eta_max:g} 1/s, "
                f"with a factor {BRAKE_FACTOR:g})"
            )
            jl.q_dot_max[c] = np.minimum(jl.q_dot_max[c], v)
    return notes


@njit(cache=True)
def limit_command(last, q_dot, a_dt):  # type: ignore[no-untyped-def]
    """The command after ``last`` towards ``q_dot``: the largest step of the same direction
    with no joint changing by more than ``a_dt`` (0: no limit), in place of ``q_dot``, and
    kept in ``last``. Returns the fraction taken (1: ``q_dot`` as it was)."""
    lam = 1.0
    for j in range(q_dot.shape[0]):
        d = abs(q_dot[j] - last[j])
        if a_dt[j] > 0.0 and d > a_dt[j]:
            lam = min(lam, a_dt[j] / d)
    for j in range(q_dot.shape[0]):
        if lam < 1.0:
            q_dot[j] = last[j] + lam * (q_dot[j] - last[j])
        last[j] = q_dot[j]
    return lam


def stop_q_dot(ctrl: Any) -> np.ndarray:
    """The q_dot of a step that ends in a stop (``Controller``'s failed steps, the safety
    supervisor's stops): zero, or in servo mode ``brake_command``."""
    if ctrl.buffers.servo[0] == 0.0:
        return np.zeros(ctrl.n)
    return brake_command(ctrl.buffers, ctrl.n, ctrl.m)


def brake_command(buffers: Any, n: int, m: int) -> np.ndarray:
    """A stopping step in servo mode: the last command (``buffers.prev[2:]``) scaled down so
    that no joint slows by more than the servo's own a_max/sum|k| dt (``servo`` vector's
    braking box; a joint whose servo has none does not limit it), in proportion, so the arms
    brake along their path; written back as the last command. Returns a copy."""
    c = buffers.prev[2 : 2 + n]
    aw = buffers.servo[2 + 2 * n + m : 2 + 3 * n + m]
    ratio = math.inf
    for j in range(n):
        if c[j] != 0.0 and aw[j] > 0.0:
            ratio = min(ratio, aw[j] / abs(c[j]))
    s = 0.0 if ratio >= 1.0 else 1.0 - ratio
    c *= s
    return c.copy()


@dataclass(frozen=True)
class ServoBound:
    """What the controller assumes of one servo model (SI; docs/controller.md).

    ``lag_rad``: per joint, the noise-free arm's distance from the commanded path delayed by
    ``delay_eq_s`` while the command keeps |q_ddot| <= ``a_cmd`` and |q_dot| <= ``v_cmd``
    (so that the servo's own limits never engage); ``margin_rad`` adds half the quantum, the
    noise and the follow tolerance (``follow_rad`` is what the follow check allows)."""

    delay_eq_s: float
    sigma2_s2: float
    gain_abs: float
    a_cmd: float
    v_cmd: float
    lag_rad: float
    margin_rad: float
    follow_rad: float


#: the presets: ``ideal`` (the arm is the command, as vfkit before servo models), a
#: position-streaming industrial arm and a cable-driven surgical arm (docs/controller.md
#: names where each number comes from)
SERVO_PRESETS: dict[str, ServoModel] = {
    "ideal": ServoModel(name="ideal", source="the ideal integrator (no servo)"),
    "industrial": ServoModel(
        name="industrial", delay_s=0.008, order=1, bandwidth_hz=30.0, v_max=2.0, a_max=40.0,
        quantum_rad=2e-6, noise_rad=0.0, follow_tol_rad=5e-5, a_cmd=5.0,
        source="assumed: one 8 ms streaming cycle of a position interface, a 30 Hz position loop, "
        "encoder counts of about 2 urad",
    ),
    "surgical": ServoModel(
        name="surgical", delay_s=0.003, order=2, bandwidth_hz=15.0, zeta=0.8, v_max=1.2, a_max=30.0,
        quantum_rad=1e-5, noise_rad=1e-5, follow_tol_rad=5e-5, a_cmd=5.0,
        source="assumed: a 1 kHz joint-state stream over CRTK topics (~3 ms), a cable-driven "
        "joint's position loop as a damped 15 Hz second-order system",
    ),
}

_FIELD_UNITS = {
    "delay_ms": ("delay_s", 1e-3), "bandwidth_hz": ("bandwidth_hz", 1.0), "order": ("order", 1),
    "zeta": ("zeta", 1.0), "v_max_rad_s": ("v_max", 1.0), "a_max_rad_s2": ("a_max", 1.0),
    "quantum_rad": ("quantum_rad", 1.0), "noise_rad": ("noise_rad", 1.0),
    "follow_tol_rad": ("follow_tol_rad", 1.0), "a_cmd_rad_s2": ("a_cmd", 1.0), "seed": ("seed", 1),
    "rows": ("rows", None),
}
#: the keys of a ``[workspace.R*.servo]`` table
SERVO_KEYS = frozenset({"preset", *_FIELD_UNITS})


def get_servo(name: str, *, where: str = "servo") -> ServoModel:
    """A servo preset by name (ConfigError naming ``where`` if unknown)."""
    if name not in SERVO_PRESETS:
        hint = did_you_mean(str(name), SERVO_PRESETS)
        raise ConfigError(where, name, f"one of {sorted(SERVO_PRESETS)}{hint}")
    return SERVO_PRESETS[name]


def servo_from_table(table: Any, *, where: str) -> ServoModel:
    """A ``[workspace.R*.servo]`` table: ``preset = NAME`` and/or fields with their units
    (``delay_ms``, ``bandwidth_hz``, ``order``, ``zeta``, ``v_max_rad_s``, ``a_max_rad_s2``,
    ``quantum_rad``, ``noise_rad``, ``follow_tol_rad``, ``a_cmd_rad_s2``, ``seed``, ``rows``)."""
    if isinstance(table, str):
        return get_servo(table, where=where)
    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table of servo fields or a preset name")
    for k in table:
        if k not in SERVO_KEYS:
            hint = did_you_mean(k, SERVO_KEYS)
            raise ConfigError(f"{where}.{k}", table[k], f"one of {sorted(SERVO_KEYS)}{hint}")
    if "preset" in table:
        base = get_servo(table["preset"], where=f"{where}.preset")
    else:
        base = ServoModel(name="custom")
    kw: dict[str, Any] = {}
    for key, (field_name, scale) in _FIELD_UNITS.items():
        if key not in table:
            continue
        v = table[key]
        if scale is None:
            kw[field_name] = v
        elif scale == 1 and field_name in ("order", "seed"):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(f"{where}.{key}", v, "an integer")
            kw[field_name] = v
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"{where}.{key}", v, "a number")
            kw[field_name] = float(v) * scale
    name = base.name if not kw else f"{base.name}+" if "preset" in table else "custom"
    try:
        return replace(base, name=name, **kw)
    except ConfigError as exc:  # name the field as the user wrote it
        back = {f: k for k, (f, _) in _FIELD_UNITS.items()}
        field = exc.field.rsplit(".", 1)[-1]
        key = back.get(field, field)
        raise ConfigError(f"{where}.{key}", table.get(key, exc.value), exc.allowed) from None


def servo_to_table(m: ServoModel) -> dict[str, Any]:
    """The table ``servo_from_table`` reads back into ``m`` (its non-default fields)."""
    if m.name in SERVO_PRESETS and SERVO_PRESETS[m.name] == m:
        return {"preset": m.name}
    out: dict[str, Any] = {}
    d = ServoModel()
    for key, (field_name, scale) in _FIELD_UNITS.items():
        v = getattr(m, field_name)
        if v != getattr(d, field_name):
            out[key] = v if scale is None or field_name in ("order", "seed") else v / scale
    return out


# -- the compiled servo ------------------------------------------------------------------
# per joint parameters (``par``, shape (n, N_SP))
SP_DELAY, SP_ORDER, SP_A, SP_ZETA, SP_VMAX, SP_AMAX, SP_QUANT, SP_NOISE, SP_DT = range(9)
N_SP = 9
# per joint state (``state``, shape (n, N_ST)): lag output, its rate (second order), the
# limited output and its velocity, the steps the arm's own limits held it off the lag
ST_Y, ST_YD, ST_OUT, ST_V, ST_SAT = range(5)
N_ST = 5


@njit(cache=True)
def _uniform(rng):  # type: ignore[no-untyped-def]
    """xorshift64* on rng[0]: a float in [-1, 1)."""
    x = rng[0]
    x ^= x >> 12
    x ^= x << 25
    x ^= x >> 27
    rng[0] = x
    r = (x * 2685821657736338717) >> 11
    return (r & ((1 << 52) - 1)) / float(1 << 51) - 1.0


@njit(cache=True)
def servo_step(par, state, ring, head, rng, q_cmd, q_meas, q_clean):  # type: ignore[no-untyped-def]
    """One control step of every joint's servo: q_cmd goes into the delay line; the lag, the
    velocity and acceleration limits move the arm; q_clean is the arm, q_meas what its
    encoders read (quantized, noisy). ``head[0]`` indexes the ring (one column per step)."""
    n = q_cmd.shape[0]
    nr = ring.shape[1]
    h = (head[0] + 1) % nr
    head[0] = h
    for j in range(n):
        ring[j, h] = q_cmd[j]
        nd = int(par[j, SP_DELAY])
        u = ring[j, (h - nd) % nr]
        dt = par[j, SP_DT]
        order = int(par[j, SP_ORDER])
        y0 = state[j, ST_Y]
        y = y0
        if order == 0:
            y = u
        elif order == 1:
            y = y + par[j, SP_A] * (u - y)
        else:
            w = par[j, SP_A]
            yd = state[j, ST_YD] + dt * (w * w * (u - y) - 2.0 * par[j, SP_ZETA] * w * state[j, ST_YD])
            state[j, ST_YD] = yd
            y = y + dt * yd
        state[j, ST_Y] = y
        out = state[j, ST_OUT]
        vmax, amax = par[j, SP_VMAX], par[j, SP_AMAX]
        if vmax > 0.0 or amax > 0.0:
            e = y - out
            v = e / dt
            v_lin = v
            if amax > 0.0:
                v0 = state[j, ST_V]
                if abs(v - v0) > amax * dt * (1.0 + 1e-9):  # saturated: brake onto the lag's output
                    # r: how far the arm was from the lag's output before this step; close it
                    # at the lag's velocity plus the braking curve's sqrt(2 a |r|)
                    vy = (y - y0) / dt
                    r = y0 - out
                    v = vy + math.copysign(min(abs(r) / dt, math.sqrt(2.0 * amax * abs(r))), r)
                v = min(max(v, v0 - amax * dt), v0 + amax * dt)
            if vmax > 0.0:
                v = min(max(v, -vmax), vmax)
            if v != v_lin:
                state[j, ST_SAT] += 1.0
            state[j, ST_V] = v
            out = out + dt * v
        else:
            state[j, ST_V] = (y - out) / dt
            out = y
        state[j, ST_OUT] = out
        q_clean[j] = out
        m = out
        qs = par[j, SP_QUANT]
        if qs > 0.0:
            m = qs * math.floor(m / qs + 0.5)
        ns = par[j, SP_NOISE]
        if ns > 0.0:
            m = m + ns * _uniform(rng)
        q_meas[j] = m


class ServoArm:
    """The servos of all arms on one joint vector (each arm's model on its joints)."""

    def __init__(
        self, models: tuple[ServoModel, ...], joints: tuple[int, ...], q0: np.ndarray, dt: float
    ) -> None:
        par = np.concatenate([np.tile(m.params(dt), (nj, 1)) for m, nj in zip(models, joints)])
        ring = max(m.delay_steps(dt) for m in models) + 1
        seed = 0
        for m in models:
            seed = seed * 1000003 + m.seed
        self.models = models
        self._setup(par, np.asarray(q0, dtype=float), ring, seed)

    @classmethod
    def from_params(cls, par: np.ndarray, q0: np.ndarray, *, ring: int, seed: int = 0) -> ServoArm:
        self = cls.__new__(cls)
        self.models = ()
        self._setup(np.ascontiguousarray(par, dtype=float), np.asarray(q0, dtype=float), ring, seed)
        return self

    def _setup(self, par: np.ndarray, q0: np.ndarray, ring: int, seed: int) -> None:
        n = len(q0)
        self.par = par
        #: per joint: lag output, its rate, the limited output (the arm), its velocity
        self.state = np.zeros((n, N_ST))
        self.state[:, ST_Y] = q0
        self.state[:, ST_OUT] = q0
        self.ring = np.tile(q0[:, None], (1, ring)).astype(float)
        self.head = np.zeros(1, dtype=np.int64)
        # the noise generator (xorshift64*: any nonzero state)
        self.rng = np.array([(seed * 0x9E3779B97F4A7C15 + 0x2545F4914F6CDD1D) & 0x7FFFFFFFFFFFFFFF or 1],
                            dtype=np.int64)
        #: the arm's joints (noise-free) and what its encoders read, after the last step
        self.q_clean = q0.copy()
        self.q_meas = q0.copy()

    @property
    def saturated_steps(self) -> int:
        """Joint-steps in which the arm's own speed or acceleration limit held it off the lag's
        output (the command asked for more than the servo can do: beyond the lag bound)."""
        return int(self.state[:, ST_SAT].sum())

    def step(self, q_cmd: np.ndarray) -> np.ndarray:
        """One control step with the new command; returns the measured joints (a view)."""
        servo_step(self.par, self.state, self.ring, self.head, self.rng,
                   np.ascontiguousarray(q_cmd, dtype=float), self.q_meas, self.q_clean)
        return self.q_meas


class CommandFollow:
    """A live loop's joint states under the servo mode's rule (docs/controller.md, "On a
    real arm"): the rows are built at the command the loop has sent, integrated here
    (``q_cmd``; a velocity-commanded arm's position follows the integral of its velocity
    commands through the same delay and lag), and the joint states as read are only
    compared with the controller's servo models run noise-free on that command
    (``check``: the follow check of the simulator, ``vfkit.sim.servo.TrialServo``)."""

    def __init__(self, ctrl: Any, q0: np.ndarray, dt: float) -> None:
        joints = tuple(c.stop - c.start for c in ctrl.problem.cols)
        self.dt = float(dt)
        self._models = tuple(replace(m, quantum_rad=0.0, noise_rad=0.0) for m in ctrl.servo_models)
        self._joints = joints
        self.tol = np.concatenate([np.full(nj, b.follow_rad) for b, nj in zip(ctrl.servo_bounds, joints)])
        self.reset(q0)

    @classmethod
    def make(cls, ctrl: Any, q0: np.ndarray, dt: float) -> CommandFollow | None:
        """The rule for ``ctrl``, or None when it builds its rows from the joint states as
        read (no servo model, all ideal, or ``rows = "measured"``)."""
        return cls(ctrl, q0, dt) if ctrl.servo_rows == "commanded" else None

    def reset(self, q: np.ndarray) -> None:
        """Start again with the arm standing at q (the loop's start, a re-arm)."""
        self.q_cmd = np.array(q, dtype=float)
        self.pred = ServoArm(self._models, self._joints, self.q_cmd, self.dt)

    def advance(self, q_dot: np.ndarray) -> None:
        """The command after one period of ``q_dot`` (as sent), and the prediction with it."""
        self.q_cmd += self.dt * np.asarray(q_dot, dtype=float)
        self.pred.step(self.q_cmd)

    def check(self, q_meas: np.ndarray) -> str | None:
        """None, or why the arm is stopped: a joint further from the prediction than the
        model's ``follow_rad`` (quantum/2 + noise + follow_tol)."""
        d = np.abs(np.asarray(q_meas, dtype=float) - self.pred.q_clean) - self.tol
        j = int(np.argmax(d))
        if d[j] <= 0.0:
            return None
        dev = float(q_meas[j] - self.pred.q_clean[j])
        return (
            f"joint {j} is {dev * 1e3:.3g} mrad from where the servo model puts it "
            f"(allowed {self.tol[j] * 1e3:.3g} mrad): the arm does not follow its servo model"
        )
