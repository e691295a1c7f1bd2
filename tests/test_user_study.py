"""The live user study without a browser: the protocol file and its errors, the
counterbalanced order, a participant's session saved atomically and resumed, a trial
recorded by the control loop's recorder, and the analysis through the simulated study's
summary."""

from __future__ import annotations

import json
import os
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.experiments.study import latin_square_tasks, summarize, williams_sequences
from vfkit.tlx import PAIRS, SUBSCALES, pair_key
from vfkit.userstudy.protocol import condition_order, load_protocol, participant_number
from vfkit.userstudy.session import SESSION_FILE, Session

GOOD = """
[study]
conditions = ["A1", "A2", "A3"]
trials_per_condition = 2
practice_trials = 1
consent = "I agree."
instructions = "Two loops."
open_question = "What was hard?"
"""


def _protocol_file(tmp_path: Path, text: str = GOOD) -> Path:
    p = tmp_path / "protocol.toml"
    p.write_text(text)
    return p


def test_default_protocol_loads():
    pr = load_protocol()
    assert pr.conditions == ("A1", "A2", "A3")
    assert pr.trials_per_condition >= 1 and pr.consent and pr.open_question
    assert set(pr.presets) >= set(pr.conditions)


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda s: s.replace("trials_per_condition = 2", "trials_per_condition = 0"), "study.trials_per_condition"),
        (lambda s: s.replace("trials_per_condition = 2", 'trials_per_condition = "2"'), "study.trials_per_condition"),
        (lambda s: s.replace("trials_per_condition = 2\n", ""), "study.trials_per_condition"),
        (lambda s: s.replace('"A3"]', '"Z9"]'), "study.conditions"),
        (lambda s: s.replace('"A3"]', '"A1"]'), "study.conditions"),
        (lambda s: s + "colour = 1\n", "study.colour"),
        (lambda s: s + "trial_timeout_s = 1\n", "study.trial_timeout_s"),
        (lambda s: s + 'practice_condition = "Z9"\n', "study.practice_condition"),
        (lambda s: s.replace('consent = "I agree."', 'consent = "  "'), "study.consent"),
        (lambda s: s.replace("open_question", "open_questions"), "study.open_questions"),
    ],
)
def test_protocol_errors_name_the_field(tmp_path, edit, field):
    p = _protocol_file(tmp_path, edit(GOOD))
    with pytest.raises(ConfigError) as e:
        load_protocol(p)
    assert e.value.field == f"{p}: {field}", e.value


def test_protocol_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="valid TOML"):
        load_protocol(_protocol_file(tmp_path, "[study\n"))
    with pytest.raises(ConfigError, match=r"\[study\]"):
        load_protocol(_protocol_file(tmp_path, "[other]\nx = 1\n"))
    with pytest.raises(ConfigError, match="protocol file"):
        load_protocol(tmp_path / "missing.toml")


def test_protocol_with_its_own_presets(tmp_path):
    (tmp_path / "mine.toml").write_text('[WIDE]\nbase = "A3"\nr_guide_mm = 9.0\n')
    p = _protocol_file(tmp_path, GOOD.replace('"A3"]', '"WIDE"]') + 'config = "mine.toml"\n')
    pr = load_protocol(p)
    assert pr.conditions[-1] == "WIDE" and pr.presets["WIDE"].r_guide_m == pytest.approx(9e-3)


def test_participant_ids():
    assert participant_number("P07") == 7 and participant_number("site-b_12") == 12
    for bad in ("Alice", "P0", "", "P 3", "x" * 40 + "1", "../P1"):
        with pytest.raises(ConfigError, match="--participant"):
            participant_number(bad)


def test_counterbalancing_is_the_simulated_studys_williams_squares(tmp_path):
    pr = load_protocol(_protocol_file(tmp_path))
    orders = [condition_order(pr, n) for n in range(1, 7)]
    assert [list(o) for o in orders] == [[pr.conditions[i] for i in s] for s in williams_sequences(3)]
    # participant n in the order of the simulated study's operator n - 1 (its first block)
    tasks = latin_square_tasks(profiles=[type("P", (), {"name": f"o{o}"})() for o in range(6)],
                               conditions=pr.conditions, trials=1, seed=0, log_dir=None)
    for n in range(1, 7):
        assert tuple(t.condition for t in tasks if t.operator_index == n - 1) == orders[n - 1]
    assert condition_order(pr, 7) == orders[0]  # 6 sequences, then again
    # balanced: each condition once in each position, each ordered pair adjacent twice
    for pos in range(3):
        assert sorted(o[pos] for o in orders) == sorted(pr.conditions * 2)
    adj = [p for o in orders for p in pairwise(o)]
    assert all(adj.count((a, b)) == 2 for a in pr.conditions for b in pr.conditions if a != b)


def _form(level: int = 50):
    return {"ratings": {s: level for s in SUBSCALES}, "choices": {pair_key(a, b): a for a, b in PAIRS}}


def test_session_steps_resume_and_refusals(tmp_path):
    pr = load_protocol(_protocol_file(tmp_path))
    s = Session.open(tmp_path / "out", "P02", pr)
    kinds = [st["kind"] for st in s.state["steps"]]
    assert kinds == ["consent", "instructions", "practice"] + (["trial"] * 2 + ["tlx"]) * 3 + [
        "open_question", "done"]
    assert s.state["order"] == list(condition_order(pr, 2))
    with pytest.raises(ConfigError, match="consent"):
        s.complete(0, {"consent": False})
    s.complete(0, {"consent": True})
    with pytest.raises(ConfigError, match="current step"):
        s.complete(5, {})
    s.complete(1, {})
    # reopened (a reload, a new server): at the same step, nothing lost
    s2 = Session.open(tmp_path / "out", "P02", pr)
    assert s2.position == 2 and s2.current["kind"] == "practice" and s2.state["resumed"] == 1
    # a changed protocol is refused for an existing session
    pr2 = load_protocol(_protocol_file(tmp_path, GOOD.replace("= 2", "= 3")))
    with pytest.raises(ConfigError, match="--protocol"):
        Session.open(tmp_path / "out", "P02", pr2)


def test_tlx_step_validated_and_scored(tmp_path):
    pr = load_protocol(_protocol_file(tmp_path, GOOD.replace("trials_per_condition = 2", "trials_per_condition = 1")
                                      .replace("practice_trials = 1", "practice_trials = 0")))
    s = Session.open(tmp_path, "P01", pr)
    s.complete(0, {"consent": True})
    s.complete(1, {})
    s.state["position"] = 3  # skip the trial (a unit test of the form only)
    bad = _form()
    bad["ratings"]["effort"] = 130
    with pytest.raises(ConfigError, match="ratings.effort"):
        s.complete(3, bad)
    assert s.position == 3
    s.complete(3, _form(40))
    r = s.state["results"]["3"]
    assert r["raw"] == 40 and r["weighted"] == pytest.approx(40.0) and r["summed"] == 240
    assert json.loads((tmp_path / "P01" / SESSION_FILE).read_text())["position"] == 4


def test_a_failed_save_leaves_the_last_good_session(tmp_path, monkeypatch):
    pr = load_protocol(_protocol_file(tmp_path))
    s = Session.open(tmp_path, "P03", pr)
    s.complete(0, {"consent": True})
    before = (tmp_path / "P03" / SESSION_FILE).read_bytes()

    def crash(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        s.complete(1, {})
    monkeypatch.undo()
    assert (tmp_path / "P03" / SESSION_FILE).read_bytes() == before  # the old file, whole
    assert not [p for p in (tmp_path / "P03").iterdir() if p.name.endswith(".tmp")]
    assert Session.open(tmp_path, "P03", pr).position == 1  # resumes at the step not saved


def _drive(preset, steps: int):
    """A person's trial as the demo's control loop runs it (control_process._Control and
    the recorder), in this process: master R2 pushed along +x in the camera frame."""
    from vfkit.teleop import default_camera
    from vfkit.userstudy.recorder import LiveTrialRecorder
    from vfkit.viz.control_process import IN_HPOS, IN_STOP, _Control
    from vfkit.viz.demo import HANDLE_OFFSETS
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    cam = default_camera(ws.suture_site)
    q = ws.q0.copy()
    n1 = ws.robots[0].n
    tips = (ws.robots[0].state(q[:n1]).t, ws.robots[1].state(q[n1:]).t)
    inputs = np.zeros(IN_STOP + 1 - IN_HPOS)
    inputs[0:6] = np.concatenate([tips[i] + HANDLE_OFFSETS[i] for i in range(2)])
    inputs[6] = inputs[10] = 1.0
    clutch = np.zeros(2)
    ctl = _Control(ws, preset, cam, q, inputs, clutch)
    rec = LiveTrialRecorder(ws=ws, preset=preset, ctrl=ctl.ctrl, camera=cam, timeout_s=steps * 1e-3)
    for k in range(steps):
        inputs[3:6] += 1e-5 * cam.R[:, 0]  # 10 mm/s
        res, f, _ = ctl.step(q, k * 1e-3, inputs, clutch)
        rec.record(q, res, ctl.mappings, ctl.masters, f)
        q = q + 1e-3 * res.q_dot
    assert rec.done
    return ws, *rec.finish(wall_s=steps * 1e-3)


def test_recorded_trial_saved_as_the_simulated_study_saves_it_and_analysed(tmp_path):
    from vfkit.teleop.record import LOG_FIELDS
    from vfkit.userstudy.analysis import analyse, render_tables
    from vfkit.viz.trial_log import load_trial_log

    pr = load_protocol(_protocol_file(tmp_path, GOOD.replace("trials_per_condition = 2", "trials_per_condition = 1")))
    s = Session.open(tmp_path, "P04", pr)
    s.complete(0, {"consent": True})
    s.complete(1, {})
    ws, arrays, meta = _drive(pr.presets["A3"], 400)
    assert arrays["t"].shape == (400,) and set(LOG_FIELDS) <= set(arrays)
    # the R2 tooltip followed its master at half the speed (motion scaling 1/2)
    assert np.linalg.norm(arrays["tip2"][-1] - arrays["tip2"][0]) > 1e-4
    row = s.record_trial(2, arrays, meta | {"input": {"device": "test"}}, workspace=ws)
    assert row["operator"] == "P04" and row["condition"] == "A3"
    log = s.log_path(s.state["steps"][2])
    for suffix in (".npz", ".json"):
        assert Path(f"{log}{suffix}").is_file()
    assert load_trial_log(f"{log}.npz").t.shape[0] == 41  # every 10th step and the last, as a study saves
    assert json.loads(Path(f"{log}.json").read_text())["operator"] == "P04"
    assert s.position == 3 and s.current["kind"] == "trial"
    # one condition's trial and form, pooled by the analysis through summarize()
    c0 = s.current["condition"]
    ws, arrays, meta = _drive(pr.presets[c0], 300)
    row2 = s.record_trial(3, arrays, meta, workspace=ws)
    s.complete(4, _form(30))
    res = analyse([tmp_path])
    assert res["participants"] == ["P04"] and res["trials"] == 1
    assert _same(res["conditions"][c0], summarize([row2], [c0])["conditions"][c0])
    assert res["workload"]["conditions"][c0]["summed"] == 180
    text = render_tables(res)
    assert "TLX summed" in text and "median time" in text


def test_analysis_of_a_simulated_study_is_its_summary(tmp_path):  # 4 simulated trials: ~3 s
    """The same code path: the rows vfkit study saved, through summarize()."""
    from vfkit.experiments.study import run_study
    from vfkit.userstudy.analysis import analyse

    s = run_study(tmp_path, operators=2, trials=1, seed=5, figures=False,
                  conditions=("A1", "A3"))
    res = analyse([tmp_path])
    assert res["participants"] == ["naive1", "naive2"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert _same(res["conditions"], on_disk["conditions"])
    assert _same(res["wilcoxon"], s["wilcoxon"])
    assert res["workload"] is None


def _same(a, b):
    """Equal, NaN equal to NaN or null (summary.json writes NaN as null)."""
    if isinstance(a, dict):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and (a != a):
        return b is None or b != b
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_rate_control_integrates_a_trace_by_its_own_times():
    """A gamepad trace replayed twice, once in other batches: the same handle path (the
    samples' times, not the arrival, set the integration); bad samples are dropped."""
    from vfkit.teleop import default_camera
    from vfkit.userstudy.devices import SPEED_M_S, RateIntegrator

    trace = json.loads((Path(__file__).parent / "data" / "gamepad_trace.json").read_text())["samples"]
    cam = default_camera()
    home = [np.zeros(3), np.array([0.03, 0.0, 0.0])]

    def run(batch):
        r = RateIntegrator(cam.R, home)
        path = []
        for k in range(0, len(trace), batch):
            for row in trace[k:k + batch]:
                v = [row[1], -row[2], row[12] - row[11], 0.0, 0.0, 0.0]
                assert r.sample(row[0], [{"v": [0.0] * 6}, {"v": v, "clutch": False}])
            path.append(r.pos[1].copy())
        return r, np.array(path)

    a, pa = run(1)
    b, pb = run(7)
    assert np.array_equal(pa[-1], pb[-1]) and np.array_equal(a.wxyz[1], b.wxyz[1])
    assert np.array_equal(a.pos[0], home[0])  # the other hand did not move
    # half deflection in camera x at t = 0 for one sample: 0.5 * SPEED * 8 ms along camera x
    r = RateIntegrator(cam.R, home)
    r.sample(0.0, [{"v": [0] * 6}, {"v": [0.5, 0, 0, 0, 0, 0]}])
    r.sample(8.0, [{"v": [0] * 6}, {"v": [0.5, 0, 0, 0, 0, 0]}])
    assert r.pos[1] - home[1] == pytest.approx(cam.R[:, 0] * 0.5 * SPEED_M_S * 8e-3, abs=1e-15)
    for bad in ([{"v": [float("nan")] * 6}, {"v": [0] * 6}], [{"v": [0] * 5}, {"v": [0] * 6}], None, [{}]):
        assert not r.sample(16.0, bad)
    assert r.stats.rejected == 4 and r.stats.samples == 2
    st = a.stats.as_dict()
    assert st["rate_hz"] == pytest.approx(125.0) and st["samples"] == len(trace)


def test_cli_flags(tmp_path, capsys):
    from vfkit.cli import main

    assert main(["study", "--operators", "1"]) == 2  # no --out, no --analyse
    assert "--out" in capsys.readouterr().err
    assert main(["study", "--live", "--out", str(tmp_path)]) == 2
    assert "--participant" in capsys.readouterr().err
    assert main(["study", "--live", "--participant", "Alice", "--out", str(tmp_path)]) == 2
    assert main(["study", "--analyse", str(tmp_path / "nowhere")]) == 2
    pr = load_protocol(_protocol_file(tmp_path))
    s = Session.open(tmp_path / "out", "P05", pr)
    s.complete(0, {"consent": True})
    assert main(["study", "--analyse", str(tmp_path / "out"), "--out", str(tmp_path / "an")]) == 0
    assert "Participants: 1, trials: 0" in capsys.readouterr().out
    assert json.loads((tmp_path / "an" / "analysis.json").read_text())["participants"] == ["P05"]


def test_a_replayed_gamepad_trace_gives_the_same_metrics_every_run():
    """The recorded-trace path offline (vfkit.userstudy.replay): the trace through the rate
    integrator, the control loop's step and the recorder at 1 ms; metrics equal to 1e-9."""
    from vfkit.presets import get_preset
    from vfkit.teleop.metrics import trial_metrics
    from vfkit.userstudy.replay import gamepad_samples, replay_samples

    rows = json.loads((Path(__file__).parent / "data" / "gamepad_trace.json").read_text())["samples"]
    samples = gamepad_samples(rows)
    preset = get_preset("A3")
    ms = []
    for _ in range(2):
        arrays, meta, ws = replay_samples(samples, preset, timeout_s=3.0)
        ms.append(trial_metrics(arrays, meta, preset=preset, entry_points=ws.entry_points,
                                thorax=ws.thorax, workspace=ws))
        assert np.ptp(arrays["tip2"], axis=0).max() > 2e-3  # the trace moved R2
    for k, v in ms[0].items():
        if isinstance(v, float) and np.isfinite(v):
            assert abs(v - ms[1][k]) <= 1e-9, k
        else:
            assert v == ms[1][k] or (v != v and ms[1][k] != ms[1][k]), k


def test_the_compiled_master_step_is_the_python_one():
    """control_process._teleop (the loop's compiled handle-follow, master pose and velocity
    filter) against _Control._follow and master_pose, the Python reference, on seeded
    random goals (far and near: both the rate-limited and the reached branches)."""
    from vfkit.presets import PRESETS
    from vfkit.teleop import default_camera
    from vfkit.viz import control_process as cp
    from vfkit.workspace import build_workspace

    ws = build_workspace()
    cam = default_camera(ws.suture_site)
    rng = np.random.default_rng(7)
    h0 = np.zeros(cp.IN_STOP + 1 - cp.IN_HPOS)
    h0[0:6] = rng.normal(size=6) * 0.05
    h0[6:14] = np.concatenate([v / np.linalg.norm(v) for v in rng.normal(size=(2, 4))])
    ctl = cp._Control(ws, PRESETS["A3"], cam, ws.q0.copy(), h0, np.zeros(2))
    ref_h, prev, vel = h0.copy(), np.array(ctl._prev), np.zeros((2, 3))
    # the compiled step's state, from the same handles
    h, c_prev, c_vel, pose = h0.copy(), np.array(ctl._prev), np.zeros((2, 3)), np.zeros((2, 7))
    for k in range(300):
        goal = ref_h.copy()
        scale = 1e-4 if k % 3 else 0.05  # within a step's reach, or far
        goal[0:6] += rng.normal(size=6) * scale
        goal[6:14] = np.concatenate([v / np.linalg.norm(v) for v in (goal[6:14].reshape(2, 4) + rng.normal(size=(2, 4)) * 10 * scale)])
        # the Python reference
        ctl.handles = ref_h
        ctl._follow(goal)
        want = [ctl.master_pose(ref_h, i) for i in range(2)]
        for i in range(2):
            vel[i] = 0.95 * vel[i] + 0.05 * (want[i][0] - prev[i]) / cp.DT
            prev[i] = want[i][0]
        cp._teleop(h, goal, np.ascontiguousarray(cam.R.T), cam.rotation, c_prev, c_vel, pose,
                   cp.HANDLE_SPEED_M_S * cp.DT, cp.HANDLE_RATE_RAD_S * cp.DT, cp.DT)
        np.testing.assert_allclose(h, ref_h, rtol=0, atol=1e-14)
        for i in range(2):
            np.testing.assert_allclose(pose[i, :3], want[i][0], rtol=0, atol=1e-14)
            np.testing.assert_allclose(pose[i, 3:], want[i][1], rtol=0, atol=1e-14)
        np.testing.assert_allclose(c_vel, vel, rtol=0, atol=1e-9)
    # and _Control.step hands the masters what _teleop computed
    run = cp._Control(ws, PRESETS["A3"], cam, ws.q0.copy(), h0, np.zeros(2))
    goal = h0.copy()
    goal[0:3] += 0.01
    run.step(ws.q0.copy(), 0.0, goal, np.zeros(2))
    for i in range(2):
        p, r = run.master_pose(run.handles, i)
        np.testing.assert_allclose(run.masters[i].position, p, rtol=0, atol=1e-14)
        np.testing.assert_allclose(run.masters[i].orientation, r, rtol=0, atol=1e-14)
    # the first step's low-passed velocity: 0.05 of the position change over one period
    moved = (run.masters[0].position - cam.R.T @ h0[0:3]) / cp.DT
    np.testing.assert_allclose(run.masters[0].velocity, 0.05 * moved, rtol=0, atol=1e-9)


def test_the_loop_never_waits_for_a_half_written_input_table():
    """control_process.read_seq_or_last: a consistent copy when the writer is done, the
    last inputs while it is half-way through (odd sequence number), never a mix."""
    from vfkit.viz.control_process import IN_HPOS, IN_SEQ, IN_STOP, SIZE, read_seq_or_last, write_seq

    a = np.zeros(SIZE)
    write_seq(a, IN_SEQ, {IN_HPOS: np.arange(6.0)})
    last = np.full(IN_STOP + 1 - IN_HPOS, -1.0)
    got = read_seq_or_last(a, IN_SEQ, IN_HPOS, IN_STOP + 1, last)
    assert got is not last and np.array_equal(got[:6], np.arange(6.0))
    a[IN_SEQ] += 1.0  # a writer half-way through
    a[IN_HPOS] = 99.0
    assert read_seq_or_last(a, IN_SEQ, IN_HPOS, IN_STOP + 1, got) is got


def test_a_pages_display_report_keeps_only_its_checked_fields():
    from vfkit.userstudy.live import display_fields

    good = {"renderer": "ANGLE (SwiftShader)", "software": True, "views": False, "view_dpr": 0.5}
    assert display_fields(good) == good
    assert display_fields(dict(good, extra=1, view_dpr=None)) == {k: good[k] for k in ("renderer", "software", "views")}
    bad = {"renderer": "x" * 201, "software": "yes", "views": 1, "view_dpr": True}
    assert display_fields(bad) == {}
    assert display_fields({"view_dpr": 0}) == {} and display_fields({"view_dpr": 9}) == {}
    assert display_fields("not a dict") == {} and display_fields(None) == {}


def _wait_for(cond, timeout_s=20.0):
    import time

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_the_input_process_writes_the_samples_in_order_and_drops_malformed_ones():
    """vfkit.userstudy.input_process: samples sent one message each on its WebSocket reach
    the control loop's input table as an in-process RateIntegrator fed the same samples in
    the same order gives them (with changing rates the handles' path depends on the order);
    a malformed message or sample is dropped and counted, the process keeps going; the
    study server's writes (push, reset) go through it; it stops on stop()."""
    import math
    from multiprocessing import shared_memory

    from websockets.sync.client import connect

    from vfkit.teleop import default_camera
    from vfkit.userstudy.devices import RateIntegrator
    from vfkit.userstudy.input_process import InputProcess
    from vfkit.viz import control_process as cp

    cam = default_camera()
    home = [np.array([0.01, 0.02, 0.03]), np.array([0.04, 0.0, -0.01])]
    shm = shared_memory.SharedMemory(create=True, size=8 * cp.SIZE)
    table = np.ndarray((cp.SIZE,), dtype=np.float64, buffer=shm.buf)
    table[:] = 0.0
    ip = InputProcess(shm.name, cam.R, home)
    try:
        assert ip.priority  # what was granted: "SCHED_FIFO 5", "nice -5" or "normal priority"
        ref = RateIntegrator(cam.R, home)
        msgs = []
        for k in range(60):
            v1 = [math.sin(0.3 * k), math.cos(0.2 * k), 0.5, 0.1 * (k % 7), -0.4, math.sin(k)]
            hands = [{"v": v1, "clutch": k % 9 == 0}, {"v": [0.2, -0.7, 0.0, 0.3, 0.0, -0.2], "clutch": False}]
            if k == 20:
                hands = [{"v": [0.0] * 5}, {"v": [0.0] * 6}]  # a malformed sample: refused
            msgs.append({"device": "gamepad", "samples": [{"t_ms": 1000.0 + 8.0 * k + (k % 3), "hands": hands}]})
        with connect(f"ws://127.0.0.1:{ip.port}/") as ws:
            for k, m in enumerate(msgs):
                ws.send(json.dumps(m))
                ref.sample(m["samples"][0]["t_ms"], m["samples"][0]["hands"])
                if k == 30:
                    ws.send("not json")  # dropped
                    ws.send("[1, 2]")  # not an object: dropped
            assert _wait_for(lambda: ip.stats()["samples"] + ip.stats()["rejected"] == len(msgs))
        st = ip.stats()
        assert (st["samples"], st["rejected"], st["device"]) == (59, 1, "gamepad")
        assert st["latency_ms_p95"] is not None
        got = cp.read_seq(table, cp.IN_SEQ, cp.IN_HPOS, cp.IN_CLUTCH + 2)
        want = np.concatenate([*ref.pos, *ref.wxyz, np.array(ref.clutch, dtype=float)])
        assert np.array_equal(got, want)
        assert int(table[cp.IN_SEQ]) % 2 == 0
        # POST /api/input's path: the same integrator
        smp = {"t_ms": 2000.0, "hands": [{"v": [1.0, 0, 0, 0, 0, 0]}, {"v": [0.0] * 6}]}
        assert ip.inputs({"device": "keyboard", "samples": [smp, {"t_ms": "x"}]}) == 1
        ref.sample(smp["t_ms"], smp["hands"])
        assert np.array_equal(table[cp.IN_HPOS:cp.IN_HPOS + 6], np.concatenate(ref.pos))
        # the study server's writes go through the one writer, in order with its questions
        ip.push({cp.IN_PRESET: 2.0, cp.IN_RESET: 3.0})
        ip.reset(home)
        assert (table[cp.IN_PRESET], table[cp.IN_RESET]) == (2.0, 3.0)
        assert np.array_equal(table[cp.IN_HPOS:cp.IN_HPOS + 6], np.concatenate(home))
        assert np.array_equal(table[cp.IN_HWXYZ:cp.IN_HWXYZ + 8], [1.0, 0, 0, 0, 1.0, 0, 0, 0])
        st = ip.stats()
        assert (st["samples"], st["rejected"], st["device"]) == (0, 0, "keyboard")
    finally:
        ip.stop()
        del table
        shm.close()
        shm.unlink()
    assert not ip.proc.is_alive()


def test_a_dragged_handle_goes_to_the_tables_one_writer_with_the_other_hand_as_it_is():
    """In vfkit study --live the demo's own writes go to the input process
    (DemoServer.push_inputs_to): a handle dragged in a view is sent with the other hand
    where the input table has it (the device's pose), not where the demo last set it; the
    scene draws the handles from the table."""
    from types import SimpleNamespace

    from vfkit.viz import control_process as cp
    from vfkit.viz.demo import DemoServer

    d = DemoServer(port=0)
    d._table = np.zeros(cp.SIZE)
    device = {cp.IN_HPOS: np.arange(6.0), cp.IN_HWXYZ: np.array([1.0, 0, 0, 0, 0, 1.0, 0, 0]),
              cp.IN_CLUTCH: np.array([0.0, 1.0])}
    cp.write_seq(d._table, cp.IN_SEQ, device)  # as the input process wrote it
    sent = []
    d.push_inputs_to = sent.append
    d._handles = [SimpleNamespace(position=(0.1, 0.2, 0.3), wxyz=(0.0, 0.0, 1.0, 0.0)), None]
    d._handle_callback(0)(None)
    (f,) = sent
    assert np.array_equal(f[cp.IN_HPOS], [0.1, 0.2, 0.3, 3.0, 4.0, 5.0])
    assert np.array_equal(f[cp.IN_HWXYZ], [0.0, 0, 1.0, 0, 0, 1.0, 0, 0])
    assert np.array_equal(f[cp.IN_CLUTCH], [0.0, 1.0])
    assert int(d._table[cp.IN_SEQ]) == 2  # not written here: the writer is push_inputs_to's
    assert [list(h) for h in d._handles_now()] == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
