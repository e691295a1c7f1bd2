"""The constraint type ``mesh``: ``MeshKeepOut`` (docs/anatomy.md)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from vfkit.constraints.base import RowConstraint, RowReport, register_constraint
from vfkit.constraints.mesh.loading import load_trimesh
from vfkit.constraints.mesh.records import K_FACE, K_PLANE, KEY_BASE, KM_FACE, KM_SHAFT, KM_TIP
from vfkit.constraints.mesh.step import (
    C_DIMS,
    C_FM,
    C_FW,
    C_IM,
    C_IW,
    C_NFM,
    C_NFW,
    C_NIM,
    C_NIW,
    C_PRM,
    D_BASE,
    D_CAP,
    D_CLOSED,
    D_MERGE,
    D_MOVING,
    D_NCHANGES,
    D_NE,
    D_NF,
    D_NN,
    D_NOVER,
    D_NV,
    D_OWNLEN,
    D_RESID,
    D_ROWS,
    D_SHAFT,
    D_UPDATE,
    MESH_ROW,
    N_CTL,
    N_DIMS,
    N_PRM,
    P_BACK,
    P_DROW,
    P_ETA,
    P_L,
    P_LV,
    P_MOT,
    P_OD,
    P_R,
    P_X,
    mesh_step,
    pack_mesh,
    work_sizes,
)
from vfkit.constraints.mesh.trimesh import PARTS, SIDES, TriMesh
from vfkit.constraints.pairs import Motion, arm_index, finite_value
from vfkit.errors import ConfigError
from vfkit.layout import K_ROWS
from vfkit.quat import Array
from vfkit.robots import RobotState


# -- the constraint ------------------------------------------------------------------------------
class _Row:
    __slots__ = ("key", "D", "n", "u", "label")

    def __init__(self, key: int, D: float, n: tuple[float, float, float], u: float, label: str) -> None:
        self.key, self.D, self.n, self.u, self.label = key, D, n, u, label


@register_constraint("mesh")
class MeshKeepOut(RowConstraint):
    """The tooltip (``part="tip"``) or the shaft segment (``"shaft"``: the last ``length_m``
    of the instrument, all of it by default, as a capsule of ``radius_m``) of ``arm`` stays
    ``d_safe_m`` away from a triangle mesh (``file``: an STL/OBJ path or ``"thorax"``), one
    VFI row per distinct closest feature within ``influence_m`` (module docstring,
    docs/anatomy.md), at most ``max_rows`` rows. ``merge=False`` gives one row per face
    instead (for comparison). The mesh may move rigidly (``velocity_m_s``, ``amplitude_m``,
    ``frequency_hz``, ``direction`` as a pair's workspace primitive)."""

    priority = 3
    #: the compiled step computes its rows itself (``kernel_rows``: the row type ``mesh_slot``,
    #: called by address; the first slot runs the query); the reference path uses ``fill_rows``
    python_rows = False

    def __init__(
        self, *, file: str, arm: Any, part: str = "tip", d_safe_m: float = 0.002,
        influence_m: float = 0.01, eta: float = 10.0, max_rows: int = 8, side: str | None = None,
        units: str = "m", radius_m: float = 0.0, length_m: float | None = None, margin_m: float = 1e-5,
        backface_m: float = 0.001, merge: bool = True, velocity_m_s: Any = None, amplitude_m: float = 0.0,
        frequency_hz: float = 0.0, direction: Any = None, use_residual: bool = True, priority: int = 3,
        name: str | None = None, workspace: Any = None,
    ) -> None:
        a = arm_index(arm, "mesh.arm")
        if part not in PARTS:
            raise ConfigError("mesh.part", part, '"tip" (the tooltip) or "shaft" (the shaft segment)')
        if not isinstance(file, str) or not file:
            raise ConfigError("mesh.file", file, '"thorax" or a path to an .stl / .obj file')
        self.d_safe_m = finite_value(d_safe_m, "mesh.d_safe_m", "a finite distance >= 0 m", minimum=0.0)
        self.influence_m = finite_value(
            influence_m, "mesh.influence_m", "a finite distance > d_safe (m)", minimum=0.0
        )
        self.radius_m = finite_value(radius_m, "mesh.radius_m", "a finite radius >= 0 m", minimum=0.0)
        self.margin_m = finite_value(margin_m, "mesh.margin_m", "a finite margin >= 0 m", minimum=0.0)
        self.backface_m = finite_value(backface_m, "mesh.backface_m", "a finite depth >= 0 m", minimum=0.0)
        if self.influence_m <= self.d_safe_m + self.radius_m + self.margin_m:
            raise ConfigError(
                "mesh.influence_m", influence_m,
                "an influence distance greater than d_safe + radius + margin "
                f"({self.d_safe_m + self.radius_m + self.margin_m:g} m)",
            )
        self.eta = finite_value(eta, "mesh.eta", "a finite gain >= 0 (1/s)", minimum=0.0)
        if isinstance(max_rows, bool) or not isinstance(max_rows, int) or not 1 <= max_rows <= 64:
            raise ConfigError("mesh.max_rows", max_rows, "an integer from 1 to 64")
        if length_m is not None:
            length_m = finite_value(length_m, "mesh.length_m", "a finite length > 0 m", minimum=0.0)
            if length_m <= 0.0:
                raise ConfigError("mesh.length_m", length_m, "a finite length > 0 m")
        if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= 6:
            raise ConfigError("mesh.priority", priority, "an integer from 0 to 6 (higher wins)")
        if units not in ("m", "mm"):
            raise ConfigError("mesh.units", units, '"m" or "mm" (the file\'s unit)')
        if side is None:
            side = "inside" if file == "thorax" else "outside"
        if side not in SIDES:
            raise ConfigError("mesh.side", side, f"one of {list(SIDES)}")
        self.motion = Motion.build("mesh", velocity_m_s, amplitude_m, frequency_hz, direction)
        self.file, self.side, self.units = file, side, units
        self.arm, self.part, self.max_rows = a, part, max_rows
        self.length_m = length_m
        self.merge = bool(merge)
        self.use_residual = bool(use_residual)
        self.priority = priority
        self.name = name or f"mesh.R{a + 1}.{part}"
        self._labels = tuple(f"{self.name}.{k}" for k in range(max_rows))
        self._workspace = workspace
        self._mesh: TriMesh | None = None
        if file != "thorax":
            self._mesh = load_trimesh(file, units=units, side=side)
        #: the step's D_safe (the bound as the rows see it) and the true boundary
        self._d_row = self.d_safe_m + self.radius_m + self.margin_m
        self._bound = self.d_safe_m + self.radius_m
        self._cap = max(16, 4 * max_rows)
        self._packed: tuple[Any, ...] | None = None
        self._ctl: np.ndarray | None = None
        self._last_key: Any = None

    @classmethod
    def example(cls, workspace: Any) -> MeshKeepOut:
        return cls(file="thorax", arm=1, part="tip", d_safe_m=0.003, influence_m=0.03, eta=20.0, max_rows=6,
                   workspace=workspace)

    @property
    def mesh(self) -> TriMesh:
        if self._mesh is None:
            self._mesh = load_trimesh(self.file, units=self.units, side=self.side, workspace=self._workspace)
        return self._mesh

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    @property
    def feature_changes(self) -> int:
        """How often the set of row features changed between successive steps (fills or
        compiled steps; a counter for tests)."""
        return 0 if self._packed is None else int(self._packed[2][D_NCHANGES])

    @property
    def budget_hits(self) -> int:
        """How many steps (fills or compiled steps) found more rows than ``max_rows``: their
        slots got the rows ``select_rows`` keeps (every direction of approach)."""
        return 0 if self._packed is None else int(self._packed[2][D_NOVER])

    # -- the query and the rows ------------------------------------------------------------------
    def _offset(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        if not self.motion.moving:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        return self.motion(t)

    def _buffers(self) -> tuple[Any, ...]:
        """The packed mesh, settings, parameters and work buffers (made at first use), with
        views of the row outputs."""
        if self._packed is None:
            m = self.mesh
            km = KM_FACE if not self.merge else (KM_SHAFT if self.part == "shaft" else KM_TIP)
            fm, im, nn = pack_mesh(m, km)
            cap, rows = self._cap, self.max_rows
            dims = np.zeros(N_DIMS, dtype=np.int64)
            dims[D_CLOSED] = m.report.closed and m.side in ("outside", "inside")
            sizes = (len(m.V), len(m.F), nn, len(m.edges), cap, rows)
            dims[[D_NV, D_NF, D_NN, D_NE, D_CAP, D_ROWS]] = sizes
            dims[D_BASE] = K_ROWS * self.arm
            dims[D_SHAFT] = self.part == "shaft"
            dims[D_MERGE] = self.merge
            dims[D_RESID] = self.use_residual
            dims[D_MOVING] = self.motion.moving
            dims[D_OWNLEN] = self.length_m is not None
            prm = np.zeros(N_PRM)
            prm[P_R], prm[P_BACK] = self.influence_m, self.backface_m
            prm[P_DROW], prm[P_ETA] = self._d_row, self.eta
            prm[P_MOT : P_MOT + 7] = self.motion.params
            if self.length_m is not None:
                prm[P_L] = self.length_m
            nfw, niw = work_sizes(cap, rows, nn)
            fw = np.zeros(nfw)
            iw = np.zeros(niw, dtype=np.int64)
            iw[5 * cap + rows : 5 * cap + 2 * rows] = -1  # no keys yet
            views = dict(
                rD=fw[5 * cap : 6 * cap], rn=fw[6 * cap : 9 * cap].reshape(cap, 3), ru=fw[9 * cap : 10 * cap],
                rkey=iw[2 * cap : 3 * cap], rf=iw[3 * cap : 4 * cap], rreg=iw[4 * cap : 5 * cap],
                slot=iw[5 * cap : 5 * cap + rows], keys=iw[5 * cap + rows : 5 * cap + 2 * rows],
            )
            self._packed = (fm, im, dims, prm, fw, iw, views, np.zeros((0, 1)), np.zeros(0))
        return self._packed

    def _control(self) -> np.ndarray:
        """The control table (``N_CTL``: the buffers' addresses and sizes) the kernel rows'
        flag points to; it and the buffers live as long as this constraint."""
        if self._ctl is None:
            fm, im, dims, prm, fw, iw = self._buffers()[:6]
            ctl = np.zeros(N_CTL, dtype=np.int64)
            ctl[[C_FM, C_NFM, C_IM, C_NIM]] = (fm.ctypes.data, fm.size, im.ctypes.data, im.size)
            ctl[[C_DIMS, C_PRM]] = (dims.ctypes.data, prm.ctypes.data)
            ctl[[C_FW, C_NFW, C_IW, C_NIW]] = (fw.ctypes.data, fw.size, iw.ctypes.data, iw.size)
            self._ctl = ctl
        return self._ctl

    def kernel_rows(self) -> list[Any] | None:
        """The slots as rows of the compiled step (row type ``mesh_slot``: slot s reads the
        buffers at the address in its flag; slot 0 runs the query): restricted-zone VFI rows
        on D with bound d_safe + radius + margin, sign -1."""
        from vfkit.kernel import KernelRow

        addr = int(self._control().ctypes.data)
        return [
            KernelRow(MESH_ROW.code, (self.arm,), True, True, False, self.eta, self._d_row, 0.0, 0.0, -1.0,
                      MESH_ROW.pack({"slot": float(s)}, self.name), addr)
            for s in range(self.max_rows)
        ]

    def diagnostics_from_distances(self, D: Sequence[float], t: float) -> tuple[RowReport, ...]:
        """``row_diagnostics`` from the kernel's distances: NaN in an inert slot (the slots
        as the last step left them)."""
        b = self._bound
        slot = self._buffers()[6]["slot"]
        return tuple((math.nan, b, math.nan) if slot[k] < 0 else (float(D[k]), b, float(D[k]) - b)
                     for k in range(self.max_rows))

    def _run(self, states: Sequence[RobotState], t: float, C: Any = None, w: Any = None, v: Any = None,
             rate: Any = None, update: bool = False) -> int:
        fm, im, dims, prm, fw, iw, _, C0, z0 = self._buffers()
        g = states[self.arm].geom
        if self.motion.moving:
            (ox, oy, oz), (vx, vy, vz) = self.motion(t)
            prm[P_OD], prm[P_OD + 1], prm[P_OD + 2] = vx, vy, vz
        else:
            ox = oy = oz = 0.0
        tt = g.t
        prm[P_X], prm[P_X + 1], prm[P_X + 2] = tt[0] - ox, tt[1] - oy, tt[2] - oz
        if self.part == "shaft":
            ll = g.l
            prm[P_LV], prm[P_LV + 1], prm[P_LV + 2] = ll[0], ll[1], ll[2]
            if self.length_m is None:
                prm[P_L] = states[self.arm].length_m
        dims[D_UPDATE] = update
        self._last_key = None
        if C is None:
            return int(mesh_step(fm, im, dims, prm, fw, iw, C0, z0, z0, z0))
        return int(mesh_step(fm, im, dims, prm, fw, iw, C, w, v, rate))

    def _evaluate(self, states: Sequence[RobotState], t: float) -> int:
        """The query and the rows at ``states`` into the row buffers (slots unchanged); the
        number of rows."""
        return self._run(states, t)

    def _row(self, j: int) -> _Row:
        b = self._buffers()[6]
        n = b["rn"][j]
        key = int(b["rkey"][j])
        return _Row(key, float(b["rD"][j]), (float(n[0]), float(n[1]), float(n[2])), float(b["ru"][j]),
                    self._label(key, int(b["rf"][j]), int(b["rreg"][j])))

    def _label(self, key: int, f: int, reg: int) -> str:
        kind, idx = divmod(key, KEY_BASE)
        if kind == K_PLANE:
            return f"plane of face {idx}"
        if kind == K_FACE:
            return f"face {idx} ({self.mesh.feature_name(f, reg)})"
        return self.mesh.feature_name(f, reg)

    def candidates(self, states: Sequence[RobotState], t: float) -> list[_Row]:
        """Every row at ``states`` (one per distinct closest feature within the influence
        distance), before the cap, in no order."""
        return [self._row(j) for j in range(self._evaluate(states, t))]

    def fill_rows(
        self, states: Sequence[RobotState], t: float, C: Array, w: Array, v: Array, rate: Array
    ) -> None:
        self._run(states, t, C, w, v, rate, update=True)
        self._last_key = (float(t), states[self.arm].geom)

    def _state_key(self, states: Sequence[RobotState], t: float) -> tuple[Any, ...]:
        g = states[self.arm].geom
        return (float(t), g.t, g.l)

    def slots(self, states: Sequence[RobotState], t: float) -> list[_Row | None]:
        """The rows as ``fill_rows`` placed them at ``states`` (the last fill's when they match;
        else evaluated with the current slot assignment, which this does not change)."""
        b = self._buffers()[6]
        if self._last_key != (float(t), states[self.arm].geom):
            self._evaluate(states, t)
        return [None if j < 0 else self._row(int(j)) for j in b["slot"]]

    def row_diagnostics(self, states: Sequence[RobotState], t: float) -> tuple[RowReport, ...]:
        out: list[RowReport] = []
        b = self._bound
        for r in self.slots(states, t):
            if r is None:
                out.append((math.nan, b, math.nan))
            else:
                out.append((r.D, b, r.D - b))
        return tuple(out)

    def features(self, states: Sequence[RobotState], t: float) -> tuple[str, ...]:
        """Per row, the mesh feature it stands for ('plane of face 3', 'edge 2-5', 'vertex 4'),
        '' for an inert row (the row label of the per-row diagnostics)."""
        return tuple("" if r is None else r.label for r in self.slots(states, t))

    def violation(self, states: Sequence[RobotState], t: float) -> float:
        nr = self._evaluate(states, t)
        if nr == 0:
            return 0.0
        return max(0.0, self._bound - float(self._buffers()[6]["rD"][:nr].min()))

    def nearest(self, states: Sequence[RobotState], t: float) -> float:
        """The smallest row distance within the influence distance (inf beyond it)."""
        nr = self._evaluate(states, t)
        return float(self._buffers()[6]["rD"][:nr].min()) if nr else math.inf
