"""vfkit.fixedla against numpy, and a guard: the modules on the control and simulation step's
path call neither BLAS (``@``, ``np.dot``, ``np.linalg``, ``np.einsum``...) nor numpy's
CPU-dispatched transcendental loops (``np.sin``, ``np.exp``, ...), whose results depend on
the CPU (docs/controller.md, "The same results on every machine")."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from vfkit import fixedla as fla

SRC = Path(__file__).resolve().parents[1] / "src" / "vfkit"
#: the step path: set-up (workspace, IK, presets), both controller backends, constraints, their
#: compiled row types and the shared geometry, objectives, teleoperation, the simulator and operator models, metrics, the safety layer
STEP_PATH = [
    "controller", "kernel", "distances.py", "geometry.py", "ik.py", "workspace", "anatomy.py", "robots.py",
    "quat.py", "presets", "layout.py", "constraints", "rowtypes", "objectives", "teleop", "sim", "safety",
]
BLAS_CALLS = {"dot", "vdot", "inner", "outer_product", "matmul", "einsum", "tensordot", "linalg", "kron"}
DISPATCHED = {
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh", "exp",
    "exp2", "expm1", "log", "log2", "log10", "log1p", "power", "float_power", "hypot", "cbrt",
}


#: files in those folders that are not on the step path: the MuJoCo model of the scene (built
#: once, for rendering and the contact metrics), and the generated mesh suite's harness (its
#: drives and checks; stress draws its placements there: not bit for bit across CPUs, while the
#: meshes it generates and the keep-out built from them are)
OFF_PATH = {"sim/scene.py", "safety/mesh_suite.py"}


def _files() -> list[Path]:
    out: list[Path] = []
    for entry in STEP_PATH:
        p = SRC / entry
        out.extend(sorted(p.rglob("*.py")) if p.is_dir() else [p])
    return [f for f in out if f.relative_to(SRC).as_posix() not in OFF_PATH]


def _offences(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ast.MatMult):
            bad.append(f"{path.name}:{node.lineno}: '@' ({ast.unparse(node)[:60]})")
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "np":
            if node.attr in BLAS_CALLS or node.attr in DISPATCHED:
                bad.append(f"{path.name}:{node.lineno}: np.{node.attr}")
        elif (
            isinstance(node, ast.Attribute) and node.attr == "dot"
            and not (isinstance(node.value, ast.Name) and node.value.id == "fla")
        ):
            bad.append(f"{path.name}:{node.lineno}: .dot")
    return bad


def test_the_step_path_calls_no_blas_and_no_cpu_dispatched_numpy_loop():
    files = _files()
    assert len(files) > 25
    bad = [b for f in files for b in _offences(f)]
    assert not bad, "use vfkit.fixedla instead:\n" + "\n".join(bad)


def test_the_guard_sees_an_offence(tmp_path):
    p = tmp_path / "x.py"
    p.write_text("import numpy as np\na = np.ones(3)\nb = a @ a\nc = np.linalg.norm(a)\nd = np.exp(a)\n")
    assert len(_offences(p)) == 3


@pytest.mark.parametrize("seed", range(5))
def test_fixedla_agrees_with_numpy(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=7), rng.normal(size=7)
    A, B = rng.normal(size=(5, 7)), rng.normal(size=(7, 4))
    S = rng.normal(size=(6, 6)) + 6 * np.eye(6)
    assert fla.dot(a, b) == pytest.approx(float(a @ b), rel=1e-13, abs=1e-14)
    assert fla.norm(a) == pytest.approx(float(np.linalg.norm(a)), rel=1e-14)
    np.testing.assert_allclose(fla.unit(a), a / np.linalg.norm(a), rtol=1e-14)
    np.testing.assert_allclose(fla.matvec(A, a), A @ a, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fla.vecmat(A[:, 0], A), A[:, 0] @ A, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fla.matmul(A, B), A @ B, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fla.matmul(A.T, A), A.T @ A, rtol=1e-12, atol=1e-13)  # a transposed view
    np.testing.assert_allclose(fla.gram(A), A.T @ A, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(fla.solve(S, a[:6]), np.linalg.solve(S, a[:6]), rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(fla.solve(S, A[:, :6].T), np.linalg.solve(S, A[:, :6].T), rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(fla.row_dots(A, A), (A * A).sum(axis=1), rtol=1e-14)
    np.testing.assert_allclose(fla.row_norms(A), np.linalg.norm(A, axis=1), rtol=1e-14)
    x = rng.uniform(-40.0, 40.0, (50, 3))
    assert np.array_equal(fla.sin(x), np.vectorize(math.sin)(x))
    assert np.array_equal(fla.powers(0.97, 30), np.array([math.pow(0.97, k) for k in range(1, 31)]))


def test_fixedla_takes_lists_ints_and_read_only_arrays_and_refuses_bad_shapes():
    ro = np.arange(3.0)
    ro.flags.writeable = False
    assert fla.dot([1, 2, 3], ro) == 8.0
    assert fla.norm((3, 4)) == 5.0
    np.testing.assert_array_equal(fla.matvec(np.eye(3, dtype=int), [1, 2, 3]), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="differ"):
        fla.dot(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match="inner dimensions"):
        fla.matmul(np.ones((2, 3)), np.ones((2, 3)))
    with pytest.raises(ValueError, match="singular"):
        fla.solve(np.zeros((3, 3)), np.ones(3))
    with pytest.raises(ValueError, match="shape"):
        fla.solve(np.ones((2, 3)), np.ones(2))


def test_fixed_order_means_left_to_right():
    """The sum is taken in index order: (1 + 1e16) - 1e16 is 0 in float64, (1e16 - 1e16) + 1 is 1."""
    assert fla.dot([1.0, 1e16, -1e16], [1.0, 1.0, 1.0]) == 0.0
    assert fla.dot([1e16, -1e16, 1.0], [1.0, 1.0, 1.0]) == 1.0
