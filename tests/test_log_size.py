"""Trial logs on disk: float32 only where no metric or comparison reads
the series, deflate only where it pays; a re-read log gives the run's metrics exactly, and
an old log (every series float64, stored) still reads."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vfkit.fileio import numeric, read_npz, save_npz
from vfkit.presets import get_preset
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.teleop.metrics import trial_metrics
from vfkit.teleop.record import LOG_DEFLATE, LOG_FLOAT32
from vfkit.viz.trial_log import load_trial_log

#: what a study trial's metrics read from a log (teleop.metrics.trial_metrics)
METRIC_SERIES = ("t", "q", "tip1", "tip2", "l1", "l2", "force1", "force2")


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("logsize")
    preset = get_preset("A3")
    spec = TrialSpec(preset=preset, profile=naive_profiles(1)[0], seed=3, timeout_s=1.5, log_path=str(d / "a3"))
    r = run_trial(spec)
    return {"dir": d, "log": d / "a3.npz", "r": r, "preset": preset}


def _metrics(log: dict[str, np.ndarray], r: dict[str, Any], preset: Any) -> dict[str, Any]:
    ws = r["workspace"]
    m = trial_metrics(log, r["meta"], preset=preset, entry_points=ws.entry_points, thorax=ws.thorax,
                      workspace=ws)
    m.pop("wall_s")
    return m


def _same(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), k
        else:
            assert x == y, (k, x, y)  # exactly, not to a tolerance


def _old_format(arrays: dict[str, np.ndarray], path: Path) -> None:
    """A log as vfkit wrote it before: every float series float64, nothing deflated."""
    save_npz(path, {k: (v.astype(np.float64) if v.dtype.kind == "f" else v) for k, v in arrays.items()})


def test_saved_log_dtypes_and_compression(trial: dict[str, Any]) -> None:
    import zipfile

    a = read_npz(trial["log"])
    for k, v in a.items():
        if v.dtype.kind == "f":
            assert v.dtype == (np.float32 if k in LOG_FLOAT32 else np.float64), k
    assert not set(METRIC_SERIES) & LOG_FLOAT32
    with zipfile.ZipFile(trial["log"]) as zf:
        packed = {i.filename[:-4] for i in zf.infolist() if i.compress_type == zipfile.ZIP_DEFLATED}
    assert packed == set(LOG_DEFLATE)
    # every series float64 and kept exactly: the float64 ones bit for bit, float32 to 1e-7
    mem = trial["r"]["log"]
    for k, v in mem.items():
        if k in LOG_FLOAT32:
            np.testing.assert_allclose(a[k], v, rtol=2e-7, atol=1e-12)
        else:
            assert np.array_equal(a[k], v), k


def test_saved_log_is_smaller_than_the_old_format(trial: dict[str, Any]) -> None:
    a = read_npz(trial["log"])
    old = trial["dir"] / "old.npz"
    _old_format(a, old)
    new_size, old_size = trial["log"].stat().st_size, old.stat().st_size
    # float32 for 5 of the 13 step series' 67 values a step and deflated t/status/active:
    # 16% on a study trial. Not a 10x saving: q and every series a metric reads
    # stay float64 (see docs/index.md, "Trial logs", for why 10x cannot be had that way)
    assert new_size <= 0.86 * old_size, (new_size, old_size)


def test_reread_log_gives_the_runs_metrics(trial: dict[str, Any]) -> None:
    r, preset = trial["r"], trial["preset"]
    mem = _metrics(r["log"], r, preset)
    disk = {k: numeric(v, k, trial["log"]) for k, v in read_npz(trial["log"]).items()}
    _same(_metrics(disk, r, preset), mem)
    tl = load_trial_log(trial["log"])
    assert np.array_equal(tl.q, r["log"]["q"]) and np.array_equal(tl.t, r["log"]["t"])
    _same(_metrics({"t": tl.t, "q": tl.q, **tl.extra}, r, preset), mem)


def test_old_format_log_still_reads(trial: dict[str, Any]) -> None:
    r, preset = trial["r"], trial["preset"]
    old = trial["dir"] / "old_log.npz"
    _old_format(r["log"], old)
    (trial["dir"] / "old_log.json").write_text(trial["log"].with_suffix(".json").read_text())
    tl = load_trial_log(old)
    assert np.array_equal(tl.q, r["log"]["q"])
    assert all(v.dtype != np.float32 for v in tl.extra.values())
    _same(_metrics({"t": tl.t, "q": tl.q, **tl.extra}, r, preset), _metrics(r["log"], r, preset))


def test_a_decimated_log_keeps_every_nth_step_and_the_runs_extremes(tmp_path: Path) -> None:
    """log_every=10 (the study's default): steps 0, 10, 20, ... and the last, bit for bit; the
    .json keeps the 1 kHz extremes of the distances and forces; about a tenth of the size."""
    import json

    from vfkit.teleop.record import BULK_LOG_EVERY, derived_series, extremes

    preset = get_preset("A3")
    spec = TrialSpec(preset=preset, profile=naive_profiles(1)[0], seed=5, timeout_s=1.234,
                     log_path=str(tmp_path / "d"), log_every=BULK_LOG_EVERY)
    r = run_trial(spec)
    full = r["log"]
    n = len(full["t"])
    a = read_npz(tmp_path / "d.npz")
    keep = np.arange(0, n, BULK_LOG_EVERY)
    if keep[-1] != n - 1:
        keep = np.append(keep, n - 1)
    assert np.array_equal(a["t"], full["t"][keep])
    for k, v in full.items():
        ref = v[keep].astype(np.float32) if k in LOG_FLOAT32 else v[keep]
        assert np.array_equal(a[k], ref), k
    meta = json.loads((tmp_path / "d.json").read_text())
    assert meta["log_every"] == BULK_LOG_EVERY
    ex = extremes(derived_series(full, ws=r["workspace"], preset=preset))
    assert meta["extremes_1khz"] == ex
    assert ex["min_shaft_distance"] <= float(a["shaft_distance"].min())
    # the same trial saved with every step
    spec1 = TrialSpec(preset=preset, profile=naive_profiles(1)[0], seed=5, timeout_s=1.234,
                      log_path=str(tmp_path / "f"))
    run_trial(spec1)
    assert (tmp_path / "d.npz").stat().st_size < 0.13 * (tmp_path / "f.npz").stat().st_size


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_log_every_must_be_a_positive_integer(bad: Any) -> None:
    from vfkit.errors import ConfigError

    with pytest.raises(ConfigError, match="log_every"):
        TrialSpec(preset=get_preset("A3"), profile=None, seed=0, log_every=bad)
