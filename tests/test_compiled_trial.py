"""The compiled trial (vfkit.sim.compiled) against the Python path of run_trial: the same
bits in every logged series, the same meta, the same final q; also where the kernel hands
steps back to Python (relaxed QPs) and where the trial completes its two loops."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.presets import get_preset, load_presets
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import SURGEONS, naive_profiles, with_model

#: meta entries that are wall-clock measurements
_CLOCK = ("wall_s", "real_time_factor")


def _both(spec: TrialSpec, **kw: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    return run_trial(spec, compiled=False, **kw), run_trial(spec, compiled=True, **kw)


def _assert_same(py: dict[str, Any], c: dict[str, Any]) -> None:
    assert py["log"].keys() == c["log"].keys()
    for k, a in py["log"].items():
        b = c["log"][k]
        assert a.dtype == b.dtype and a.shape == b.shape, k
        assert np.array_equal(a, b), (k, float(np.abs(a.astype(float) - b.astype(float)).max()))
    mp = {k: v for k, v in py["meta"].items() if k not in _CLOCK}
    mc = {k: v for k, v in c["meta"].items() if k not in _CLOCK}
    assert mp == mc
    assert np.array_equal(py["final_q"], c["final_q"])


_SLOW = pytest.mark.slow  # the same path as the others; the full set runs in the slow suite


@pytest.mark.parametrize(
    ("preset", "model", "profile"),
    [
        pytest.param("A1", "paced", 0, marks=_SLOW), pytest.param("A2", "paced", 1, marks=_SLOW),
        ("A3", "paced", 2), pytest.param("A3", "reactive", 3, marks=_SLOW), ("B2", "reactive", -1),
    ],
)
def test_compiled_trial_gives_the_python_paths_bits(preset: str, model: str, profile: int) -> None:
    prof = SURGEONS[0] if profile < 0 else naive_profiles()[profile]
    (prof,) = with_model([prof], model)
    spec = TrialSpec(preset=get_preset(preset), profile=prof, seed=11 + profile, timeout_s=1.2, practice_index=2)
    py, c = _both(spec)
    assert py["meta"]["steps"] == 1200
    _assert_same(py, c)


def test_steps_the_kernel_hands_back_are_finished_the_same(tmp_path: Path, workspace: Any) -> None:
    """A keep-out ball around R2's starting tooltip: the QP is relaxed on some steps (Python's
    relaxed solve in the middle of a compiled block), and the trial stays bit-identical."""
    from vfkit.presets import make_controller

    p = [float(x) for x in make_controller(get_preset("A3"), workspace).states(workspace.q0)[1].t]
    cfg = tmp_path / "ball.toml"
    cfg.write_text(
        '[BALL]\nbase = "A3"\n\n[[BALL.constraints]]\ntype = "point_point"\narm = 2\n'
        f'point = [{p[0]!r}, {p[1]!r}, {p[2]!r}]\nradius_mm = 3.0\nzone = "restricted"\nname = "ball"\n'
    )
    spec = TrialSpec(preset=load_presets(cfg)["BALL"], profile=naive_profiles()[0], seed=1, timeout_s=1.0)
    py, c = _both(spec, ws=workspace)
    assert py["meta"]["relaxed_steps"] > 0
    _assert_same(py, c)


@pytest.mark.parametrize("stop", [True, pytest.param(False, marks=_SLOW)])
def test_a_completed_trial_ends_on_the_same_step(stop: bool) -> None:
    prof = dataclasses.replace(naive_profiles()[0], loop_time_s=1.5)
    spec = TrialSpec(preset=get_preset("A3"), profile=prof, seed=4, timeout_s=6.5)  # done at 5.9 s
    py, c = _both(spec, stop_at_completion=stop)
    assert py["meta"]["completed"]
    assert (py["meta"]["steps"] < 6500) == stop
    _assert_same(py, c)


def test_compiled_true_where_the_python_path_is_needed_is_refused() -> None:
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles()[0], seed=0, timeout_s=0.05)
    with pytest.raises(ConfigError, match="compiled"):
        run_trial(spec, compiled=True, row_extremes=True)


def test_the_ablation_without_force_guidance_gives_the_same_bits() -> None:
    """``guidance_force=False`` (reproduce's A3_no_force_guidance): the flag reaches the
    compiled forces as it reaches ForceFeedback."""
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles()[4], seed=21, timeout_s=0.8,
                     guidance_force=False)
    py, c = _both(spec)
    _assert_same(py, c)
    with_force = run_trial(dataclasses.replace(spec, guidance_force=True))
    assert not np.array_equal(with_force["log"]["force2"], c["log"]["force2"])
