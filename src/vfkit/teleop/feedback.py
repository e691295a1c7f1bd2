"""Cartesian impedance force feedback with guidance (paper Eqs. 15-16, docs/vfi.md section 4).

For master i, in the master (camera) frame:

  Gamma_i = -eta_f gamma t_err_i  -/+ eta_f (1 - gamma) g  - eta_V v_i,master

* ``t_err_i = t_d,i - t_i`` (desired minus actual slave tooltip): the spring pulls the
  master back toward where the slave really is, so the operator feels a fixture that stops
  the slave ("reduces the tracking error").
* ``g = t_2 - t_c``, t_c the point of the guide cylinder (radius r_guide about R1's shaft
  line) closest to R2's tooltip. Physical intent, not the paper's printed signs (which would
  push R2 away from the cylinder): on master 2 the force is ``-eta_f (1-gamma) g`` (moves
  R2's tooltip toward the cylinder); on master 1 it is ``+eta_f (1-gamma) g`` (moves R1,
  hence its cylinder, toward R2's tooltip).
* Slave errors are seen from the master as the master displacement that would command
  them: ``e_master = R_cam^T e_world / motion_scaling``. With motion scaling 1/2 a 1 mm
  slave error is a 2 mm master error, so the felt stiffness per slave metre is
  eta_f / s. (The alternative reading, rotation only, would halve every force.)
* The guidance term exists only where the TGC does (A3, B2). Without it gamma is 1 (as in
  ``make_controller``): the force is the plain impedance of Marinho et al. 2019.
* The total force is saturated (norm) at ``force_limit_n`` (3.3 N, the device's limit).
"""

from __future__ import annotations

import numpy as np

from vfkit import fixedla as fla
from vfkit.errors import ConfigError
from vfkit.quat import Array
from vfkit.teleop.master import RelativeMapping
from vfkit.teleop.numerics import feedback_forces


def guide_error(t1: Array, l1: Array, t2: Array, r_guide_m: float) -> tuple[Array, float]:
    """(g = t2 - t_c in world m, signed radial error |radial| - r_guide in m).

    t_c is the point of the (infinite) guide cylinder about R1's shaft line closest to t2.
    """
    d = t2 - t1
    radial = d - fla.dot(d, l1) * l1
    rho = fla.norm(radial)
    if rho < 1e-12:
        return np.zeros(3), -r_guide_m
    e = rho - r_guide_m
    return (e / rho) * radial, e


class ForceFeedback:
    """The two master forces of one control step."""

    def __init__(
        self,
        *,
        eta_f: float,
        eta_v: float,
        gamma: float,
        guidance: bool,
        r_guide_m: float,
        force_limit_n: float,
    ) -> None:
        for name, v in (("eta_f", eta_f), ("eta_v", eta_v), ("force_limit_n", force_limit_n)):
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(name, v, "a finite value >= 0")
        self.eta_f = float(eta_f)
        self.eta_v = float(eta_v)
        self.gamma = float(gamma) if guidance else 1.0
        self.guidance = guidance
        self.r_guide_m = float(r_guide_m)
        self.force_limit_n = float(force_limit_n)

    @classmethod
    def from_preset(cls, preset: object) -> ForceFeedback:
        return cls(
            eta_f=preset.eta_f,  # type: ignore[attr-defined]
            eta_v=preset.eta_v,  # type: ignore[attr-defined]
            gamma=preset.gamma,  # type: ignore[attr-defined]
            guidance=bool(preset.has_guidance),  # type: ignore[attr-defined]
            r_guide_m=preset.r_guide_m,  # type: ignore[attr-defined]
            force_limit_n=preset.force_limit_n,  # type: ignore[attr-defined]
        )

    def forces(
        self,
        *,
        mappings: tuple[RelativeMapping, RelativeMapping],
        tips: tuple[Array, Array],
        l1: Array,
        master_velocities: tuple[Array, Array],
    ) -> tuple[Array, Array]:
        """(Gamma_1, Gamma_2) in the master frame (N), saturated.

        t_err_i and g are seen from master i as ``m.slave_to_master_vector`` (R_cam^T / s);
        the numerics are ``vfkit.teleop.numerics.feedback_forces``."""
        m1, m2 = mappings
        out = np.empty((2, 3))
        f64 = np.float64
        feedback_forces(
            m1.target_position.astype(f64, copy=False), m2.target_position.astype(f64, copy=False),
            np.asarray(tips[0], dtype=f64), np.asarray(tips[1], dtype=f64), np.asarray(l1, dtype=f64),
            np.asarray(master_velocities[0], dtype=f64), np.asarray(master_velocities[1], dtype=f64),
            m1._R, m2._R, m1.scaling, m2.scaling,
            self.eta_f, self.eta_v, self.gamma, self.guidance, self.r_guide_m, self.force_limit_n, out,
        )
        return out[0], out[1]
