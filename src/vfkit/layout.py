"""The coefficient layout shared by every constraint row and objective row (named once here).

Every row of the control QP is linear in each arm's stacked kinematic matrix

    K = [J_t; J_l; J_m; J_r]    (K_ROWS x n_joints)

J_t (3 rows): tooltip translation; J_l (3): shaft direction; J_m (3): Plücker moment of the
shaft line; J_r (4): rotation quaternion. A row is given as plain-float coefficients over
K for each arm it acts on: ``row_block = c @ K``. Coefficient rows of a whole QP are laid
out arm after arm, ``K_ROWS`` columns per arm (see ``docs/controller.md``).

Distance Jacobians use only the first ``GEOM_ROWS`` (J_t, J_l, J_m); tracking also J_r.
(numba: compiled constants; the kernel freezes these in, see ``vfkit.numba_cache``.)
"""

from __future__ import annotations

#: rows of one arm's stacked K = [J_t; J_l; J_m; J_r]
K_ROWS = 13
#: the rows of K that distance Jacobians combine: [J_t; J_l; J_m]
GEOM_ROWS = 9
#: row slices of K
K_T = slice(0, 3)
K_L = slice(3, 6)
K_M = slice(6, 9)
K_R = slice(9, 13)


def arm_block(arm: int) -> slice:
    """The columns of arm ``arm``'s coefficients in a stacked coefficient row."""
    return slice(K_ROWS * arm, K_ROWS * (arm + 1))


def arm_geom_block(arm: int) -> slice:
    """The [J_t; J_l; J_m] columns (distance Jacobians) of arm ``arm`` in a stacked row."""
    return slice(K_ROWS * arm, K_ROWS * arm + GEOM_ROWS)
