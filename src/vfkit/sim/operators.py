"""Simulated operators for the double loop (paper Section V; docs/paper.md).

What one simulated person does, every control step (dt = 1 ms):

1. Sees the scene through the endoscope with a reaction delay ``reaction_delay_s``
   (visual-motor loop; human reaction to visual errors is 150-250 ms).
2. Keeps in mind an intended path: R2's tooltip twice around R1's shaft on a circle about
   R1's shaft line (as they perceive it, delayed), at an axial offset ``axial_offset_m``
   beyond R1's tip (so that R2's shaft passes beyond R1's tip). Their perception is
   imperfect: a per-person radius bias and axial bias, plus slow drift (Ornstein-Uhlenbeck
   processes) of the loop centre, radius and depth. Drift along the camera's view axis is
   larger (the paper's users: "depth was hard to perceive" in the 2D image).
3. Advances along the path at their own pace (``loop_time_s`` for two loops, with speed
   jitter), never getting more than ``max_lead_rad`` ahead of where they see the tooltip
   (if the robot is held back by a fixture they wait for it).
4. Moves the hand so the master commands that path (they have learned the mapping), plus a
   slow visual correction (a leaky integrator of the delayed tooltip-vs-intent error, with
   the depth component seen only ``depth_perception`` as well) and physiological tremor
   (8-12 Hz).
5. Holds the master through a compliant hand: mass-spring-damper between the hand and the
   master handle, so the master yields to the rendered force by about
   F / hand_stiffness. A soft grip (expert, the paper's conjecture) yields more.
   The non-dominant hand holds master 1 roughly still with the same kind of grip and a
   smaller tremor.

All trajectories of noise (drift, tremor, jitter) are pre-generated from the trial's seed,
so a trial is reproducible whatever process runs it.

Two models of the pace (``OperatorProfile.model``; docs/operators.md)
--------------------------------------------------------------------
``"paced"`` (the default): steps 1-5 above; the person's voluntary speed ignores what they
feel, only ``max_lead_rad`` holds them back.

``"reactive"``: the same person (same noise trajectories, hand, visual loop), whose planned
angular speed is multiplied by a factor s in [min_speed_factor, 1] and whose drift shrinks
when they move slower:

  s = max(s_min, s_W * s_F)

* Boundary nearness, s_W = min(1, c / c_ref). Steering law, local form (Accot & Zhai 1997,
  CHI, "Beyond Fitts' law: models for trajectory-based HCI tasks"): the speed through a
  tunnel is proportional to its width, v = W / tau. Only the proportionality is used; the
  time constant tau depends on device and scale and is not used (nor verified here).
  W is taken as 2 c, c the clearance the operator sees (reaction-delayed view) between the
  two instruments: the segment distance of R1's shaft and R2's shaft (entry point to tip)
  minus ``contact_distance_m`` (3.5 mm: two 3.5 mm instruments touch; it is also the
  shaft-shaft fixture's boundary r_min of A2/A3, docs/paper.md). The person's own pace
  holds while W exceeds their own effective width W_e = sqrt(2 pi e) sigma = 4.133 sigma
  (the "effective width" of a normal spread, Crossman/Welford, used for Fitts' law by
  MacKenzie 1992 and for steering by Kulikov, MacKenzie & Stuerzlinger 2005, CHI EA),
  sigma = their drift SD after practice; so c_ref = W_e / 2 = 2.07 sigma (2.5-4 mm for the
  naive users).
* Resistance, s_F = 1 - (F_res - F_th)+ / (B v_own), low-passed with time constant
  ``reaction_delay_s``. F_res is the component of the force on master 2 against the
  planned motion (the loop's tangent); lateral (guidance) force does not slow. F_th
  (``force_threshold_n``, 0.03 N): detection threshold of a force on the fingertips,
  28.9-33.5 mN in "Perceptual thresholds for single vs. multi-finger haptic interaction"
  (2010, UW multi-finger haptic display; the numbers from its abstract; authors and venue
  not verified here). Above it the voluntary drive yields like the hand's own damper:
  B = 2 zeta sqrt(K m) (the hand model below) and v_own the planned master speed, so a
  resistance of F_th + B v_own / 2 halves the pace (0.14-0.19 N for the naive users). This
  linear force-velocity form is a modelling choice: no published fit of "slowing per
  newton of felt resistance" was found (haptic tunnels can even speed steering up:
  Dennerlein, Martin & Hasser 2000, CHI), so no other value is claimed.
* Care, signal-dependent noise (Harris & Wolpert 1998, Nature 394: noise SD proportional
  to the motor command; execution noise is a large part of movement variability, van
  Beers, Haggard & Wolpert 2004, J Neurophysiol): the innovations of the centre, radius and
  axial drift are scaled by s ** care_exponent (1: SD proportional to speed), so a person
  who moves at s for longer than drift_tau_s wanders s times as much. The depth drift
  (a perception error, not an execution one) and the tremor are not scaled.
* min_speed_factor (0.3, the floor the paced model also puts on its speed jitter; not a
  published value): a person does not stop for good.

With no force and a clearance above c_ref, the reactive operator moves exactly as the paced
one (s = 1; the drift equals the pre-generated one up to rounding).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy.signal import lfilter

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.sim import numerics
from vfkit.teleop.master import CameraFrame, MasterDevice, RelativeMapping

#: effective moving mass of hand + master handle (kg); a few hundred grams for a pen-grip
#: haptic stylus held with the fingers and wrist
HAND_MASS_KG = 0.3
#: hand-master damping ratio (near-critical, as measured for wrist/finger endpoint dynamics)
HAND_DAMPING_RATIO = 0.7
#: the operator models (``OperatorProfile.model``)
OPERATOR_MODELS = ("paced", "reactive")
#: axis distance at which two 3.5 mm instruments touch (docs/paper.md: rigid 3.5 mm
#: instruments, r_min 3.5 mm)
INSTRUMENT_CONTACT_M = 3.5e-3
#: length of R1's shaft the reactive operator watches (docs/paper.md: straight 0.25 m shafts)
SHAFT_LENGTH_M = 0.25


@dataclass(frozen=True)
class OperatorProfile:
    """One simulated person. Lengths in metres (slave side unless said), times in seconds.

    Parameter (typical range used) -- why:
      hand_stiffness_n_per_m (120-600): grip stiffness of the hand on the master; human
        endpoint stiffness is a few hundred N/m and rises with co-contraction (tense grip).
      reaction_delay_s (0.17-0.25): visual reaction delay.
      tremor_freq_hz (8-12), tremor_rms_m (0.1-0.35 mm, at the master): physiological tremor.
      drift_sigma_m (0.5-2 mm), drift_tau_s (1.5-3 s): slow wandering of the perceived loop
        (centre, radius, axial offset); the main source of guide error, i.e. skill.
      radius_bias_m, axial_bias_m: a person's systematic error in loop size and depth.
      depth_perception (0.3-0.8): fraction of an error along the view axis that is seen.
      loop_time_s (11-16 s): own pace for two loops (paper's medians 14.6-17.1 s in sim).
      speed_jitter (0.1-0.2): relative OU variation of the angular speed.
      visual_gain_per_s (2), visual_leak_s (1): the visual correction loop (gain x leak ~ 2,
        i.e. a proportional-like correction that does not fully cancel a held force).
      max_lead_rad (0.6): how far ahead of the seen tooltip the intent may run.
      r1_tremor_scale (0.5): non-dominant hand tremor relative to the dominant one.
      learning (0.2): drift reduction with practice, 1 - learning (1 - exp(-k/4)) at the
        k-th trial of the session.
      model ("paced" or "reactive"): how the voluntary pace responds to what is felt and
        seen (module docstring; docs/operators.md). The fields below are read by the
        reactive model only:
      force_threshold_n (0.03): force detection threshold on the fingertips (29-34 mN
        measured, see the module docstring); resistance below it is not reacted to.
      effective_width_sd (4.133): W_e = 4.133 sigma, the effective width of a normal spread
        (sqrt(2 pi e)); the person slows once the clearance is below W_e / 2.
      care_exponent (1.0): drift innovations scale as s ** care_exponent (signal-dependent
        noise, SD proportional to the command); 0 switches the care effect off.
      min_speed_factor (0.3): the floor of the speed factor s, in (0, 1].
    """

    name: str
    hand_stiffness_n_per_m: float
    reaction_delay_s: float
    tremor_freq_hz: float
    tremor_rms_m: float
    drift_sigma_m: float
    drift_tau_s: float
    radius_bias_m: float
    axial_bias_m: float
    depth_perception: float
    loop_time_s: float
    speed_jitter: float = 0.15
    visual_gain_per_s: float = 2.0
    visual_leak_s: float = 1.0
    max_lead_rad: float = 0.6
    r1_tremor_scale: float = 0.5
    learning: float = 0.2
    model: str = "paced"
    force_threshold_n: float = 0.03
    effective_width_sd: float = 4.133
    care_exponent: float = 1.0
    min_speed_factor: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or self.model not in OPERATOR_MODELS:
            raise ConfigError("operator.model", self.model, "one of " + ", ".join(map(repr, OPERATOR_MODELS)))
        for k, v in asdict(self).items():
            if k in ("name", "model"):
                continue
            if not np.isfinite(v):
                raise ConfigError(f"operator.{k}", v, "a finite number")
            if k not in ("radius_bias_m", "axial_bias_m") and v < 0:
                raise ConfigError(f"operator.{k}", v, "a value >= 0")
        if not 0.0 < self.depth_perception <= 1.0:
            raise ConfigError("operator.depth_perception", self.depth_perception, "in (0, 1]")
        if self.loop_time_s <= 0 or self.hand_stiffness_n_per_m <= 0:
            raise ConfigError("operator.loop_time_s", self.loop_time_s, "a positive time")
        if not 0.0 < self.min_speed_factor <= 1.0:
            raise ConfigError("operator.min_speed_factor", self.min_speed_factor, "in (0, 1]")

    def with_name(self, name: str) -> OperatorProfile:
        return replace(self, name=name)


def with_model(profiles: Iterable[OperatorProfile], model: str) -> list[OperatorProfile]:
    """The same people with operator model ``model`` ("paced" or "reactive"; ConfigError
    naming ``operator.model`` otherwise)."""
    return [replace(p, model=model) for p in profiles]


def naive_profiles(n: int = 6, *, seed: int = 0) -> list[OperatorProfile]:
    """``n`` distinct naive users (engineering students, no medical experience), seeded.

    Tense grip (stiff), poorer depth perception, more drift and bias, a faster own pace.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7919]))
    out = []
    for i in range(n):
        out.append(
            OperatorProfile(
                name=f"naive{i + 1}",
                hand_stiffness_n_per_m=float(rng.uniform(250.0, 450.0)),
                reaction_delay_s=float(rng.uniform(0.18, 0.25)),
                tremor_freq_hz=float(rng.uniform(8.0, 12.0)),
                tremor_rms_m=float(rng.uniform(0.15e-3, 0.35e-3)),
                drift_sigma_m=float(rng.uniform(1.2e-3, 2.0e-3)),
                drift_tau_s=float(rng.uniform(1.5, 3.0)),
                radius_bias_m=float(rng.normal(0.0, 0.8e-3)),
                axial_bias_m=float(rng.normal(0.0, 1.5e-3)),
                depth_perception=float(rng.uniform(0.3, 0.5)),
                loop_time_s=float(rng.uniform(11.0, 15.0)),
            )
        )
    return out


#: The intermediate surgeon: firm grip (moves the master "less softly"), moderate skill.
INTERMEDIATE = OperatorProfile(
    name="intermediate",
    hand_stiffness_n_per_m=450.0,
    reaction_delay_s=0.20,
    tremor_freq_hz=9.5,
    tremor_rms_m=0.2e-3,
    drift_sigma_m=1.5e-3,
    drift_tau_s=2.5,
    radius_bias_m=0.8e-3,
    axial_bias_m=1.0e-3,
    depth_perception=0.5,
    loop_time_s=16.0,
    speed_jitter=0.12,
    learning=0.05,
)

#: The expert surgeon: soft grip (paper's conjecture: more room for the fixtures to assist),
#: small drift and bias, little tremor.
EXPERT = OperatorProfile(
    name="expert",
    hand_stiffness_n_per_m=120.0,
    reaction_delay_s=0.18,
    tremor_freq_hz=10.5,
    tremor_rms_m=0.1e-3,
    drift_sigma_m=0.6e-3,
    drift_tau_s=2.5,
    radius_bias_m=0.3e-3,
    axial_bias_m=0.5e-3,
    depth_perception=0.8,
    loop_time_s=16.0,
    speed_jitter=0.08,
    learning=0.05,
)

SURGEONS = (EXPERT, INTERMEDIATE)


def _ou(rng: np.random.Generator, n: int, k: int, *, sigma: float, tau: float, dt: float) -> Array:
    """n samples of k independent stationary OU processes (std sigma, time constant tau)."""
    a = math.exp(-dt / tau)
    b = sigma * math.sqrt(1.0 - a * a)
    w = rng.standard_normal((n, k))
    x = lfilter([b], [1.0, -a], w, axis=0)
    x0 = rng.standard_normal(k) * sigma  # stationary start
    return x + np.outer(fla.powers(a, n), x0)


@dataclass
class View:
    """What the operator sees at one instant (world frame, m)."""

    t1: Array
    l1: Array
    t2: Array
    angle: float  # accumulated angle of R2's tooltip about R1's shaft (rad)


class SimulatedOperator:
    """Both hands of one simulated person during one trial."""

    #: the trial's noise trajectories (drawn by ``_draw_noise``, then views of the numerics
    #: buffer): the loop's drift [centre u, centre v, radius, axial] and its depth drift, each
    #: hand's tremor, the speed jitter and the non-dominant hand's drift
    drift: Array
    depth_drift: Array
    tremor: Array
    speed: Array
    r1_drift: Array

    def __init__(
        self,
        *,
        profile: OperatorProfile,
        rng: np.random.Generator,
        camera: CameraFrame,
        mappings: tuple[RelativeMapping, RelativeMapping],
        masters: tuple[MasterDevice, MasterDevice],
        entry_point_2: Array,
        shaft_direction_2: Array,
        r_guide_m: float,
        axial_offset_m: float = 0.003,
        dt: float = 1e-3,
        duration_s: float = 60.0,
        practice_index: int = 0,
        basis_reference: Array | None = None,
        contact_distance_m: float = INSTRUMENT_CONTACT_M,
        shaft_length_m: float = SHAFT_LENGTH_M,
    ) -> None:
        p = profile
        self.p = p
        self.dt = dt
        self.camera = camera
        self.mappings = mappings
        self.masters = masters
        self.entry2 = np.asarray(entry_point_2, dtype=float)
        self.l2_0 = np.asarray(shaft_direction_2, dtype=float)
        self.r2_0 = mappings[1].target_rotation.copy()
        self.r_nominal = r_guide_m
        self.axial_nominal = axial_offset_m
        self.ref = camera.R[:, 2] if basis_reference is None else np.asarray(basis_reference, dtype=float)
        self.n = int(np.ceil(duration_s / dt)) + 2
        practice = 1.0 - p.learning * (1.0 - math.exp(-practice_index / 4.0))
        sig = p.drift_sigma_m * practice
        self._draw_noise(rng, sig)
        self.delay_steps = max(1, int(round(p.reaction_delay_s / dt)))
        self.total_angle = 4.0 * np.pi
        self.hand_home = [m.position.copy() for m in masters]
        self.K = p.hand_stiffness_n_per_m
        self.B = 2.0 * HAND_DAMPING_RATIO * np.sqrt(self.K * HAND_MASS_KG)
        self.k = 0
        self._make_buffer(self._step_parameters(sig, contact_distance_m, shaft_length_m))

    def _draw_noise(self, rng: np.random.Generator, sig: float) -> None:
        """The trial's noise trajectories, drawn from ``rng`` in this order: the drift of the
        loop ([centre u, centre v, radius, axial]) and of its depth, each hand's tremor, the
        speed jitter and the non-dominant hand's drift (drift SD ``sig`` after practice)."""
        p, n, dt = self.p, self.n, self.dt
        self.drift = _ou(rng, n, 4, sigma=sig, tau=p.drift_tau_s, dt=dt)
        self.depth_drift = _ou(rng, n, 1, sigma=sig * 0.8, tau=p.drift_tau_s * 1.5, dt=dt)[:, 0]
        # tremor: 3 axes per hand, frequency-modulated sinusoid with OU amplitude modulation
        self.tremor = np.zeros((2, n, 3))
        for h, scale in ((0, p.r1_tremor_scale), (1, 1.0)):
            f = p.tremor_freq_hz * (1.0 + _ou(rng, n, 3, sigma=0.05, tau=0.5, dt=dt))
            phase = 2 * np.pi * np.cumsum(f, axis=0) * dt + rng.uniform(0, 2 * np.pi, 3)
            amp = np.sqrt(2.0) * p.tremor_rms_m * scale
            env = np.clip(1.0 + _ou(rng, n, 3, sigma=0.3, tau=0.3, dt=dt), 0.0, None)
            self.tremor[h] = amp * env * fla.sin(phase)
        self.speed = np.clip(1.0 + _ou(rng, n, 1, sigma=p.speed_jitter, tau=1.0, dt=dt)[:, 0], 0.3, None)
        self.r1_drift = _ou(rng, n, 3, sigma=0.3e-3, tau=3.0, dt=dt)  # non-dominant hand, master m

    def _step_parameters(self, sig: float, contact_distance_m: float, shaft_length_m: float) -> Array:
        """The parameter vector of ``vfkit.sim.numerics.operator_step`` (its ``P_*`` slots)."""
        p, dt = self.p, self.dt
        par = np.zeros(numerics.N_OP_PARAMS)
        par[numerics.P_DT] = dt
        par[numerics.P_DELAY] = self.delay_steps
        par[numerics.P_TOTAL] = self.total_angle
        par[numerics.P_LOOP_T] = p.loop_time_s
        par[numerics.P_MAX_LEAD] = p.max_lead_rad
        par[numerics.P_R_NOM] = self.r_nominal
        par[numerics.P_R_BIAS] = p.radius_bias_m
        par[numerics.P_AX_NOM] = self.axial_nominal
        par[numerics.P_AX_BIAS] = p.axial_bias_m
        par[numerics.P_DEPTH] = p.depth_perception
        par[numerics.P_VGAIN] = p.visual_gain_per_s
        par[numerics.P_VLEAK] = p.visual_leak_s
        par[numerics.P_K] = self.K
        par[numerics.P_B] = self.B
        par[numerics.P_MASS] = HAND_MASS_KG
        # the reactive model's (docs/operators.md); the paced model does not read them
        par[numerics.P_MODEL] = numerics.MODEL_REACTIVE if p.model == "reactive" else numerics.MODEL_PACED
        par[numerics.P_DRIFT_A] = math.exp(-dt / p.drift_tau_s) if p.drift_tau_s > 0 else 0.0
        par[numerics.P_F_TH] = p.force_threshold_n
        par[numerics.P_C_REF] = max(0.5 * p.effective_width_sd * sig, 1e-9)
        par[numerics.P_CARE] = p.care_exponent
        par[numerics.P_S_MIN] = p.min_speed_factor
        par[numerics.P_TAU_F] = max(p.reaction_delay_s, dt)
        par[numerics.P_CONTACT] = contact_distance_m
        par[numerics.P_SHAFT_L] = shaft_length_m
        return par

    def _make_buffer(self, par: Array) -> None:
        """The one buffer the per-step numerics run on (``vfkit.sim.numerics.operator_slots``):
        the parameters, the noise trajectories (read from the buffer from now on), the start
        state and the views of what each step reads and writes."""
        n = self.n
        lay, buf, views = numerics.make_buffer(numerics.operator_slots(n), numerics.N_OB)
        lay[numerics.OB_N] = n
        self._lay, self._buf = lay, buf
        views[numerics.OB_PAR][:] = par
        for slot, value in (
            (numerics.OB_DRIFT, self.drift), (numerics.OB_DEPTH, self.depth_drift),
            (numerics.OB_TREMOR, self.tremor), (numerics.OB_SPEED, self.speed),
            (numerics.OB_R1DRIFT, self.r1_drift), (numerics.OB_R, self.camera.R),
            (numerics.OB_REF, self.ref), (numerics.OB_ENTRY2, self.entry2), (numerics.OB_L20, self.l2_0),
            (numerics.OB_R20, self.r2_0), (numerics.OB_HOME1, self.hand_home[0]),
        ):
            views[slot][...] = value
        # the noise trajectories are read from the buffer from now on
        self.drift, self.depth_drift = views[numerics.OB_DRIFT], views[numerics.OB_DEPTH]
        self.tremor = views[numerics.OB_TREMOR]
        self.speed, self.r1_drift = views[numerics.OB_SPEED], views[numerics.OB_R1DRIFT]
        self._st = views[numerics.OB_ST]
        self._st[numerics.OP_THETA0] = np.nan
        self._st[numerics.OP_XDRIFT : numerics.OP_XDRIFT + 4] = self.drift[0]
        self._st[numerics.OP_SF] = 1.0
        self._st[numerics.OP_S] = 1.0
        for i, m in enumerate(self.masters):
            self._st[numerics.OP_HPREV + 3 * i : numerics.OP_HPREV + 3 * i + 3] = m.position
        self._intents = views[numerics.OB_INTENTS]  # the intended point of each step (ring of n)
        self._view = views[numerics.OB_VIEW]
        self._forces = views[numerics.OB_FORCES]
        self._mpos, self._mvel = views[numerics.OB_MPOS], views[numerics.OB_MVEL]
        self._morient = views[numerics.OB_MORIENT2]

    @property
    def progress(self) -> float:
        """Planned angle travelled so far (rad)."""
        return float(self._st[numerics.OP_PROGRESS])

    @property
    def speed_factor(self) -> float:
        """The reactive model's last speed factor s (1 for the paced model)."""
        return float(self._st[numerics.OP_S])

    @property
    def intent(self) -> Array:
        """Where this person means R2's tooltip to be now (world m)."""
        return self._intents[max(self.k - 1, 0) % self.n].copy()

    def step(self, view: View, forces: tuple[Array, Array]) -> None:
        """Advance both hands and masters by one dt, given the current view and master forces.

        1. the view seen ``delay_steps`` ago; 2. the pace along the path, never more than
        ``max_lead_rad`` ahead of the seen tooltip; 3. the intended point on the perceived
        loop (drift, biases, depth); 4. the hand: the master position that commands the
        intent, plus the leaky visual correction and tremor; R2's orientation pivoting
        about its entry point; 5. each hand-master mass-spring-damper with the force felt.
        (The numerics: ``vfkit.sim.numerics.operator_step``.)
        """
        v = self._view
        v[0:3] = view.t1
        v[3:6] = view.l1
        v[6:9] = view.t2
        v[9] = view.angle
        F = self._forces
        F[0] = forces[0]
        F[1] = forces[1]
        m1, m2 = self.masters
        mpos, mvel = self._mpos, self._mvel
        mpos[0] = m1.position
        mpos[1] = m2.position
        mvel[0] = m1.velocity
        mvel[1] = m2.velocity
        mp = self.mappings[1]
        numerics.operator_entry(
            self.k, self._lay, self._buf, mp.master_anchor_p, mp.slave_anchor_p, mp.scaling, mp._M
        )
        # fresh arrays for the masters (a caller may keep the previous step's)
        m1.position, m2.position = mpos[0].copy(), mpos[1].copy()
        m1.velocity, m2.velocity = mvel[0].copy(), mvel[1].copy()
        m2.orientation = self._morient.copy()
        self.k += 1
