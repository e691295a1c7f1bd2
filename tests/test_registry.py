"""One extension point: every registered constraint type, a user's included (registered in
this file alone), is finite-difference checked, and computed the same by both backends
(rows and per-row diagnostics); vfkit's own types run inside the compiled kernel, and so
does a user's compiled type (one class and one registration here, and the example of
docs/extending.md run as its own module). A row type's parameter schema that does not match
its function is refused at registration, naming the parameter.
The parametrisation comes from the registry: there is no list to keep."""

import importlib
import inspect
import re
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from conftest import check_distance_fd
from vfkit import kernel
from vfkit.constraints import (
    CONSTRAINT_TYPES,
    CompiledConstraint,
    KernelSpec,
    VFIConstraint,
    Zone,
    register_constraint,
)
from vfkit.controller import OPTIMAL, Controller
from vfkit.errors import ConfigError
from vfkit.geometry import G_L, G_T
from vfkit.objectives import Damping, Pose, PoseTracking
from vfkit.rowtypes import ROW_TYPES, Param, offsets

DOCS = Path(__file__).resolve().parents[1] / "docs"


@register_constraint("test_tooltip_keep_in")
class TooltipKeepIn(VFIConstraint):
    """A user's type: ||t - c||^2 <= r^2 for one arm's tooltip (defined in this test file)."""

    def __init__(self, *, arm, center, radius_m, eta=10.0):
        super().__init__(name=f"keep_in.R{arm + 1}", zone=Zone.SAFE, eta=eta, bound_m=radius_m)
        self.arm = arm
        self.center = tuple(float(x) for x in center)

    @classmethod
    def example(cls, workspace):
        return cls(arm=1, center=workspace.entry_points[1], radius_m=0.2)

    def coefficients(self, states, t):
        tx, ty, tz = states[self.arm].geom.t
        e = (tx - self.center[0], ty - self.center[1], tz - self.center[2])
        return e[0] ** 2 + e[1] ** 2 + e[2] ** 2, ((self.arm, (2 * e[0], 2 * e[1], 2 * e[2], 0, 0, 0, 0, 0, 0)),), 0.0


# -- a user's compiled pair type: one class, one registration ------------------------------------
TSP_PARAMS = (Param("depth"),)
(P_DEPTH,) = offsets(TSP_PARAMS)


@njit(cache=True)
def tooltip_shaft_point(ga, gb, La, Lb, p, flag, t, ca, cb):
    """|t_a - q_b|^2 with q_b = t_b - depth l_b, the point ``depth`` back along arm b's shaft."""
    d = p[P_DEPTH]
    ex = ga[G_T] - (gb[G_T] - d * gb[G_L])
    ey = ga[G_T + 1] - (gb[G_T + 1] - d * gb[G_L + 1])
    ez = ga[G_T + 2] - (gb[G_T + 2] - d * gb[G_L + 2])
    ca[0], ca[1], ca[2] = 2.0 * ex, 2.0 * ey, 2.0 * ez
    cb[0], cb[1], cb[2] = -2.0 * ex, -2.0 * ey, -2.0 * ez
    cb[3], cb[4], cb[5] = 2.0 * d * ex, 2.0 * d * ey, 2.0 * d * ez
    return ex * ex + ey * ey + ez * ez, 0.0


@register_constraint("test_tooltip_shaft_point", geometry=tooltip_shaft_point, params=TSP_PARAMS)
class TooltipShaftPoint(CompiledConstraint):
    """A user's compiled pair: arm ``arm``'s tooltip keeps ``radius_m`` from the point
    ``depth_m`` back along ``other_arm``'s shaft (defined in this test file)."""

    def __init__(self, *, arm=1, other_arm=0, depth_m, radius_m, eta=10.0, zone="restricted"):
        super().__init__(name=f"shaft_point.R{arm + 1}", zone=Zone.parse(zone), eta=eta, bound_m=radius_m,
                         margin_m=1e-5)
        self.arm, self.other_arm, self.depth_m = arm, other_arm, float(depth_m)

    @classmethod
    def example(cls, workspace):
        return cls(depth_m=0.05, radius_m=0.01)

    def kernel_spec(self):
        return KernelSpec(self.row_type, (self.arm, self.other_arm), {"depth": self.depth_m})


NAMES = sorted(CONSTRAINT_TYPES)
#: the types whose rows come from a distance (the others, rate limits and the mesh's Python
#: rows, are checked by their rows on both backends below)
VFI_NAMES = [n for n in NAMES if issubclass(CONSTRAINT_TYPES[n], VFIConstraint)]
H = 1e-7


def test_every_registered_type_is_checked(workspace):
    """The parametrised checks below cover the types registered when this module was
    imported; types registered later (other test files, a user's plugin) are checked here."""
    assert len(NAMES) >= 15 and "test_tooltip_keep_in" in NAMES
    assert {"point_point", "point_line", "line_point", "point_plane", "plane_point", "line_line",
            "segment_segment"} <= set(NAMES)
    late = sorted(set(CONSTRAINT_TYPES) - set(NAMES))
    for name in late:
        test_registered_type_jacobian_fd(workspace, name)
        test_registered_type_rows_same_on_both_backends(workspace, name)
    assert len(NAMES) + len(late) == len(CONSTRAINT_TYPES)
    with pytest.raises(Exception, match="not taken"):
        register_constraint("entry_sphere")(TooltipKeepIn)


def _states(ws, q):
    return ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:])


@pytest.mark.parametrize("name", VFI_NAMES)
def test_registered_type_jacobian_fd(workspace, name):
    con = CONSTRAINT_TYPES[name].example(workspace)
    assert isinstance(con, VFIConstraint), f"{name}: its example is not a distance constraint"
    check_distance_fd(workspace, con, np.random.default_rng(zlib.crc32(name.encode())), 20)


@pytest.mark.parametrize("name", NAMES)
def test_registered_type_rows_same_on_both_backends(workspace, name):
    con = CONSTRAINT_TYPES[name].example(workspace)
    kw = dict(robots=workspace.robots, constraints=[con], objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)])
    comp, ref = Controller(**kw), Controller(**kw, backend="reference")
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = workspace.q0 + rng.normal(scale=0.2, size=12)
        st = _states(workspace, q)
        a, b = comp.build(st, 0.4, []), ref.build(st, 0.4, [])
        for x, y in ((a.W, b.W), (a.w, b.w), (a.W, con.rows(st, 0.4)[0])):
            scale = max(float(np.max(np.abs(y))), 1e-300)
            np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-10 * scale, err_msg=name)
    # the per-row diagnostics of a step (the kernel's distances vs the reference's)
    targets = [Pose(s.t, s.r) for s in _states(workspace, workspace.q0)]
    da = comp.step(workspace.q0, 0.4, targets).diagnostics()
    db = ref.step(workspace.q0, 0.4, targets).diagnostics()
    assert list(da) == list(con.labels) == list(db)
    for label in con.labels:
        np.testing.assert_allclose(da[label][:3], db[label][:3], rtol=0, atol=1e-9, err_msg=name)
    python_rows = getattr(type(con), "python_rows", False)  # by design (vfkit.constraints.mesh)
    if (type(con).__module__.startswith("vfkit.") and not python_rows) or isinstance(con, CompiledConstraint):
        assert not comp.python_blocks, f"{name}: a compiled type runs on the Python fallback"


def test_a_users_compiled_type_runs_in_the_kernel_by_its_c_entry_point(workspace):
    con = TooltipShaftPoint.example(workspace)
    rt = TooltipShaftPoint.row_type
    assert rt.name == "test_tooltip_shaft_point" and not rt.builtin
    (row,) = con.kernel_rows()
    assert row.op == rt.code and row.params == (0.05,)
    ip, _ = kernel.pack_rows([row], [0])
    assert ip[0, kernel.I_FN] == rt.extern_address() != 0
    ctrl = Controller(robots=workspace.robots, constraints=[con],
                      objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)])
    assert not ctrl.python_blocks
    st = ctrl.states(workspace.q0)
    D, blocks, zeta = con.coefficients(st, 0.0)
    q2 = st[0].t - 0.05 * st[0].l
    assert D == pytest.approx(float(np.sum((st[1].t - q2) ** 2)), rel=1e-12)
    res = ctrl.step(workspace.q0, 0.0, [Pose(s.t, s.r) for s in st])
    assert res.diagnostics()["shaft_point.R2"].distance_m == pytest.approx(np.sqrt(D), rel=1e-12)


def _bad_geometry_source(reads):
    """A row-type function (in its own namespace) that reads the P_ offsets ``reads``."""
    ns = {"njit": njit, "G_T": G_T}
    body = " + ".join(f"p[{n}]" for n in reads) or "0.0"
    src = f"def geometry(ga, gb, La, Lb, p, flag, t, ca, cb):\n    return ga[G_T] + {body}, 0.0\n"
    exec(src, ns)  # noqa: S102 - a test's fixture
    return ns


@pytest.mark.parametrize(
    "params, reads, offsets_given, named",
    [
        ((Param("dept"),), ["P_DEPTH"], {"P_DEPTH": 0}, "depth"),  # misnamed in the schema
        ((Param("depth"), Param("radius")), ["P_DEPTH"], {"P_DEPTH": 0, "P_RADIUS": 1}, "radius"),  # never read
        ((Param("depth"),), ["P_DEPTH", "P_RADIUS"], {"P_DEPTH": 0, "P_RADIUS": 1}, "radius"),  # missing
        ((Param("point", 3), Param("depth")), ["P_POINT", "P_DEPTH"], {"P_POINT": 0, "P_DEPTH": 1}, "depth"),  # order
    ],
)
def test_a_wrong_schema_is_refused_at_registration_naming_the_parameter(params, reads, offsets_given, named):
    ns = _bad_geometry_source(reads)
    ns.update(offsets_given)
    geometry = njit(ns["geometry"])
    before = set(CONSTRAINT_TYPES)

    class Bad(CompiledConstraint):
        @classmethod
        def example(cls, workspace):
            raise AssertionError

    with pytest.raises(ConfigError) as e:
        register_constraint("test_bad_schema", geometry=geometry, params=params)(Bad)
    assert named in str(e.value.field) or e.value.value == named, (e.value.field, e.value.value)
    assert set(CONSTRAINT_TYPES) == before and "test_bad_schema" not in ROW_TYPES


def test_a_compiled_constraint_pickles_after_use(workspace):
    import copy
    import pickle

    for name in ("entry_sphere", "line_line", "moving_plane"):
        con = CONSTRAINT_TYPES[name].example(workspace)
        con.kernel_rows()
        back = pickle.loads(pickle.dumps(con))
        assert back.kernel_rows() == con.kernel_rows() == copy.deepcopy(con).kernel_rows()


def test_kernel_params_by_name_are_checked_when_packed():
    rt = TooltipShaftPoint.row_type
    assert rt.pack({"depth": 0.1}) == (0.1,)
    with pytest.raises(ConfigError, match="depth"):
        rt.pack({})
    with pytest.raises(ConfigError, match="depth"):
        rt.pack({"dpth": 0.1})
    with pytest.raises(ConfigError, match="1 float"):
        rt.pack({"depth": (0.1, 0.2)})


def test_every_built_in_row_type_is_dispatched_by_the_kernel():
    """The kernel's dispatch is generated from the registry: a one-row table of each built-in
    type (both flags), at random arm geometry, gives in the compiled ``constraint_rows`` the
    type's own distance, coefficient blocks and residual (its geometry run as Python)."""
    from vfkit.kernel import dispatch, tables
    from vfkit.layout import GEOM_ROWS, K_ROWS

    builtins = [rt for rt in ROW_TYPES.values() if rt.builtin]
    assert len(builtins) >= 8 and set(dispatch.BUILTIN_ROW_TYPES) == set(builtins)
    rng = np.random.default_rng(5)
    nj = GEOM_ROWS  # K's first GEOM_ROWS rows the identity: W's row is the coefficient blocks
    S = np.zeros((2, tables.S_K + K_ROWS * nj))
    L = np.array([0.3, 0.25])
    for a in range(2):
        t, u = rng.normal(scale=0.05, size=3), rng.normal(size=3)
        u /= np.linalg.norm(u)
        S[a, tables.S_T : tables.S_K] = (*t, *u, *np.cross(t, u), *(t - L[a] * u))
        for i in range(GEOM_ROWS):
            S[a, tables.S_K + i * nj + i] = 1.0
    nj_arr, col0 = np.array([nj, nj], dtype=np.int64), np.array([0, nj], dtype=np.int64)
    for rt in builtins:
        for flag in (0, 1):
            p = tuple(rng.normal(scale=0.05, size=rt.size))
            row = kernel.KernelRow(rt.code, (0, 1), False, True, False, 0.0, 0.0, 0.0, 0.0, 1.0, p, flag)
            ip, fp = kernel.pack_rows([row], [0])
            assert ip[0, kernel.I_FN] == 0, rt.name  # called directly, not through a C entry point
            W, w, v, rate, dist = np.zeros((1, 2 * nj)), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1)
            kernel.constraint_rows(ip, fp, S, L, nj_arr, col0, 0.7, W, w, v, rate, np.zeros(2 * GEOM_ROWS + 1), dist)
            ga, gb = tuple(S[0, tables.S_T : tables.S_K]), tuple(S[1, tables.S_T : tables.S_K])
            D, ca, cb, zeta = rt.evaluate(ga, gb, L[0], L[1], p, flag, 0.7)
            np.testing.assert_allclose([dist[0], rate[0]], [D, zeta], rtol=1e-12, atol=1e-15, err_msg=rt.name)
            np.testing.assert_allclose(W[0], (*ca, *cb), rtol=1e-12, atol=1e-15, err_msg=rt.name)


def test_a_built_in_code_is_refused_outside_vfkit_rowtypes_and_after_the_kernel_is_made():
    """A code under FIRST_EXTERN_CODE is a built-in type: the module vfkit.rowtypes.<name>,
    registered before the kernel generated its dispatch; any other type gets a code of its own."""
    from vfkit.rowtypes import FIRST_EXTERN_CODE, register_row_type

    with pytest.raises(ConfigError, match="a built-in type is the module vfkit.rowtypes.test_late"):
        register_row_type("test_late", tooltip_shaft_point, TSP_PARAMS, code=500)
    ns = {"njit": njit, "G_T": G_T, "G_L": G_L, "P_DEPTH": P_DEPTH, "__name__": "vfkit.rowtypes.test_late"}
    src = inspect.getsource(tooltip_shaft_point.py_func).replace("@njit(cache=True)\n", "")
    exec(src.replace("tooltip_shaft_point", "geometry"), ns)  # noqa: S102 - a module's function, by its name
    with pytest.raises(ConfigError, match="the kernel's dispatch is made"):
        register_row_type("test_late", njit(ns["geometry"]), TSP_PARAMS, code=500)
    assert "test_late" not in ROW_TYPES and TooltipShaftPoint.row_type.code >= FIRST_EXTERN_CODE


def test_every_built_in_row_type_is_in_the_table_of_docs_vfi_md():
    text = (DOCS / "vfi.md").read_text(encoding="utf-8").split("## 5. Generic primitive pairs", 1)[1]
    for name, rt in ROW_TYPES.items():
        if rt.builtin and name != "entry_speed":  # a rate limit: docs/vfi.md section 4, EntryPointSpeed
            assert f"| `{name}`" in text or f"`{name}` (" in text, f"docs/vfi.md section 5 does not list row type {name}"


def _docs_example():
    """The Python block of docs/extending.md that defines the compiled type (``# my_orbit.py``)."""
    text = (DOCS / "extending.md").read_text(encoding="utf-8")
    (block,) = [b for b in re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M) if b.startswith("# my_orbit.py")]
    return block


def test_the_compiled_type_of_docs_extending_md_end_to_end(workspace, tmp_path, monkeypatch):
    """The docs' example as a module outside the package: registered by importing it,
    finite-difference checked, the same rows on both backends without the Python fallback,
    and its moving boundary held to 0.05 mm in closed loop with the target outside it."""
    (tmp_path / "my_orbit.py").write_text(_docs_example(), encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "orbit_keep_in"
    CONSTRAINT_TYPES.pop(name, None)  # a second run in one process imports it afresh
    ROW_TYPES.pop(name, None)
    sys.modules.pop("my_orbit", None)
    mod = importlib.import_module("my_orbit")
    try:
        assert CONSTRAINT_TYPES[name] is mod.OrbitKeepIn
        test_registered_type_jacobian_fd(workspace, name)
        test_registered_type_rows_same_on_both_backends(workspace, name)
        con = mod.OrbitKeepIn.example(workspace)
        ctrl = Controller(
            robots=workspace.robots, constraints=[con],
            objectives=[PoseTracking(arm=1, weight=1.0, alpha=0.999, eta=50.0), Damping(arms=[0, 1], weight=1.0, lam=0.01)],
        )
        assert not ctrl.python_blocks
        st0 = ctrl.states(workspace.q0)
        goal = Pose(st0[1].t + np.array([0.0, 0.0, 0.012]), st0[1].r)  # 12 mm away: outside the 5 mm sphere
        q = workspace.q0.copy()
        worst, active = 0.0, 0
        for k in range(1500):
            t = k * 1e-3
            res = ctrl.step(q, t, [Pose(st0[0].t, st0[0].r), goal])
            assert res.status == OPTIMAL
            active += con.name in res.active
            q = q + 1e-3 * res.q_dot
            worst = max(worst, con.violation(ctrl.states(q), t + 1e-3))
        assert active > 100 and worst <= 0.05e-3, (active, worst)
    finally:
        CONSTRAINT_TYPES.pop(name, None)
        ROW_TYPES.pop(name, None)
        sys.modules.pop("my_orbit", None)


_BUILT_IN_SCRIPT = """
import sys
from pathlib import Path

import numpy as np

import vfkit
from vfkit import kernel
from vfkit.constraints import CompiledConstraint, KernelSpec, Zone
from vfkit.controller import OPTIMAL, Controller
from vfkit.objectives import Damping, Pose
from vfkit.rowtypes import ROW_TYPES
from vfkit.workspace import build_workspace

assert Path(vfkit.__file__).parent == Path(sys.argv[1]), vfkit.__file__  # the copy of the package
rt = ROW_TYPES[sys.argv[2]]
assert rt.builtin and rt in kernel.dispatch.BUILTIN_ROW_TYPES


class UsesIt(CompiledConstraint):
    squared = False

    def __init__(self, arm, z0):
        super().__init__(name="uses_it", zone=Zone.RESTRICTED, eta=10.0, bound_m=0.0)
        self.arm, self.z0 = arm, z0

    def kernel_spec(self):
        return KernelSpec(rt, (self.arm,), {"z0": self.z0})


ws = build_workspace()
t0 = ws.robots[1].state(ws.q0[6:]).t
con = UsesIt(1, float(t0[2]) - 0.003)
ip, _ = kernel.pack_rows(con.kernel_rows(), [0])
assert ip[0, kernel.I_FN] == 0  # called directly by the dispatch, not through a C entry point
kw = dict(robots=ws.robots, constraints=[con], objectives=[Damping(arms=[0, 1], weight=1.0, lam=0.1)])
comp, ref = Controller(**kw), Controller(**kw, backend="reference")
assert not comp.python_blocks
rng = np.random.default_rng(1)
for _ in range(5):
    q = ws.q0 + rng.normal(scale=0.1, size=12)
    st = (ws.robots[0].state(q[:6]), ws.robots[1].state(q[6:]))
    a, b = comp.build(st, 0.3, []), ref.build(st, 0.3, [])
    assert np.any(a.W != 0.0) and np.isfinite(a.w).all()
    np.testing.assert_allclose(a.W, b.W, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(a.w, b.w, rtol=1e-10, atol=1e-14)
st = comp.states(ws.q0)
res = comp.step(ws.q0, 0.0, [Pose(s.t, s.r) for s in st])
assert res.status == OPTIMAL, res.status
assert abs(res.diagnostics()["uses_it"].distance_m - 0.003) < 1e-12
print("dispatched", rt.name, rt.code)
"""


def _docs_built_in_example():
    """The block of docs/extending.md that is a built-in row type (``# src/vfkit/rowtypes/...``):
    (its path under the package, its name, its text)."""
    text = (DOCS / "extending.md").read_text(encoding="utf-8")
    (block,) = [b for b in re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)
                if b.startswith("# src/vfkit/rowtypes/")]
    rel = block.splitlines()[0].removeprefix("# src/")
    return rel, Path(rel).stem, block


def test_a_built_in_row_type_added_as_docs_extending_md_says(tmp_path):
    """docs/extending.md's built-in type, added as it says: its one module dropped into the
    package's rowtypes/ (of a copy of the package, in a process of its own with its own numba
    cache), and nothing else edited. The compiled step calls it directly (no C entry point,
    no Python fallback) and its rows are the reference backend's from the same function."""
    import os
    import shutil
    import subprocess

    import vfkit

    rel, name, block = _docs_built_in_example()
    assert name not in ROW_TYPES
    pkg = tmp_path / "vfkit"
    shutil.copytree(Path(vfkit.__file__).parent, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    assert not (tmp_path / rel).exists()
    (tmp_path / rel).write_text(block, encoding="utf-8")
    env = dict(os.environ, PYTHONPATH=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", _BUILT_IN_SCRIPT, str(pkg), name], env=env,
                         capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-4000:]
    assert out.stdout.split() == ["dispatched", name, "50"], out.stdout
