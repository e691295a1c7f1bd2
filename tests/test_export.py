"""`vfkit export`: trial logs as ROS 2 bags in MCAP (docs/export.md).

A short real trial is logged, exported, and read back with two readers that share no code
with the writer: rosbags' MCAP reader with its own CDR deserialiser and the standard ROS 2
message types (Humble), and the mcap package's reader with mcap-ros2-support's decoder,
which decodes with the schemas embedded in the file.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vfkit.cli import main
from vfkit.constraints import VFIConstraint
from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import save_npz
from vfkit.interop import ros2_messages as msgs
from vfkit.interop.commands import parse_rate, parse_start
from vfkit.interop.mcap_export import JOINT_NAMES, export_mcap, topic_token
from vfkit.presets import get_preset, make_controller
from vfkit.quat import rotation_matrix
from vfkit.sim.loop import TrialSpec, run_trial
from vfkit.sim.operators import naive_profiles
from vfkit.workspace import build_workspace

# a keep-out floor for R2's tooltip, 20 mm below the suture site (never reached): a
# registered constraint type of the preset's own, exported through its coefficients()
FLOOR = (("arm", 2), ("normal", (0.0, 0.0, 1.0)), ("offset_mm", -20.0), ("side", "above"),
         ("type", "tooltip_plane"))
ROS_TOPIC = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


@pytest.fixture(scope="module")
def trial(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("export")
    preset = get_preset("A3").replace(constraints=(FLOOR,))
    spec = TrialSpec(preset=preset, profile=naive_profiles(1)[0], seed=5, timeout_s=0.3, log_path=str(d / "a3"))
    run_trial(spec)
    log = d / "a3.npz"
    with np.load(log) as z:
        arrays = {k: z[k] for k in z.files}
    out = d / "a3.mcap"
    summary = export_mcap(log, out)
    return {"dir": d, "log": log, "a": arrays, "out": out, "summary": summary, "preset": preset,
            "meta": json.loads(log.with_suffix(".json").read_text())}


def read_rosbags(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, Any]]:
    """topic -> [(log time ns, message)] with rosbags (its MCAP reader, the ROS 2 Humble
    types); and topic -> connection."""
    from rosbags.rosbag2.storage_mcap import McapReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    r = McapReader(path)
    r.open()
    try:
        out: dict[str, list[tuple[int, Any]]] = {c.topic: [] for c in r.connections}
        for conn, t_ns, data in r.messages(r.connections):
            out[conn.topic].append((t_ns, ts.deserialize_cdr(data, conn.msgtype)))
            # byte for byte what rosbags' serialiser makes of the same message
            assert bytes(ts.serialize_cdr(out[conn.topic][-1][1], conn.msgtype)) == bytes(data)
        return out, {c.topic: c for c in r.connections}
    finally:
        r.close()


def xyz(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


def test_export_reads_back_with_the_log_values(trial: dict[str, Any]) -> None:
    a, out, preset = trial["a"], trial["out"], trial["preset"]
    n = len(a["t"])
    assert n == 300
    got, conns = read_rosbags(out)
    distances = [f"/vfkit/constraints/{x}/{k}" for x in (
        "entry_sphere/R1", "entry_sphere/R2", "shaft_shaft", "lvf/cylinder", "lvf/plane_min", "lvf/plane_max",
        "plane/R2/above") for k in ("distance", "margin")]
    expected_types = {
        "/vfkit/meta": "std_msgs/msg/String",
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/vfkit/joint_states": "sensor_msgs/msg/JointState",
        "/vfkit/R1/tooltip_pose": "geometry_msgs/msg/PoseStamped",
        "/vfkit/R2/tooltip_pose": "geometry_msgs/msg/PoseStamped",
        "/vfkit/R1/target_pose": "geometry_msgs/msg/PoseStamped",
        "/vfkit/R2/target_pose": "geometry_msgs/msg/PoseStamped",
        "/vfkit/master1/wrench": "geometry_msgs/msg/WrenchStamped",
        "/vfkit/master2/wrench": "geometry_msgs/msg/WrenchStamped",
        "/vfkit/guidance/guide_error": "std_msgs/msg/Float64",
        **{t: "std_msgs/msg/Float64" for t in distances},
    }
    assert {t: c.msgtype for t, c in conns.items()} == expected_types
    assert all(ROS_TOPIC.match(t) for t in expected_types)  # names `ros2 bag play` can publish
    counts = {t: len(v) for t, v in got.items()}
    assert counts == {t: 1 if t in ("/vfkit/meta", "/tf_static") else n for t in expected_types}
    assert trial["summary"]["skipped"] == {}
    assert {t: d["messages"] for t, d in trial["summary"]["topics"].items()} == counts
    for c in conns.values():
        assert c.ext.serialization_format == "cdr"
        assert c.ext.offered_qos_profiles[0].reliability.name == "RELIABLE"
    assert conns["/vfkit/meta"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert conns["/vfkit/joint_states"].ext.offered_qos_profiles[0].durability.name == "VOLATILE"

    t_ns = np.rint(a["t"] * 1e9).astype(np.int64)
    for topic in expected_types:
        times = [tn for tn, _ in got[topic]]
        assert times == t_ns[: len(times)].tolist()  # log time = trial time (start 0)
        m = got[topic][-1][1]
        if hasattr(m, "header"):
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == times[-1]

    # joint states: the logged q; velocity the forward difference (the commanded q_dot)
    js = [m for _, m in got["/vfkit/joint_states"]]
    assert list(js[0].name) == list(JOINT_NAMES) == [f"R{a}_joint{j}" for a in (1, 2) for j in range(1, 7)]
    pos = np.array([m.position for m in js])
    vel = np.array([m.velocity for m in js])
    np.testing.assert_allclose(pos, a["q"], rtol=0, atol=1e-12)
    fd = np.diff(a["q"], axis=0) / np.diff(a["t"])[:, None]
    np.testing.assert_allclose(vel[:-1], fd, rtol=0, atol=1e-9)
    np.testing.assert_allclose(vel[-1], fd[-1], rtol=0, atol=1e-9)
    assert all(len(m.effort) == 0 for m in js)

    # tooltip poses: the logged tips, oriented by forward kinematics (z = the logged shaft)
    ws = build_workspace()
    for arm in (1, 2):
        poses = [m.pose for _, m in got[f"/vfkit/R{arm}/tooltip_pose"]]
        assert got[f"/vfkit/R{arm}/tooltip_pose"][0][1].header.frame_id == "world"
        np.testing.assert_allclose([xyz(p.position) for p in poses], a[f"tip{arm}"], rtol=0, atol=1e-12)
        for k in (0, 137, n - 1):
            o = poses[k].orientation
            R = rotation_matrix(np.array([o.w, o.x, o.y, o.z]))
            np.testing.assert_allclose(R[:, 2], a[f"l{arm}"][k], rtol=0, atol=1e-9)
            st = ws.robots[arm - 1].state(a["q"][k, 6 * (arm - 1): 6 * arm])
            np.testing.assert_allclose(R, rotation_matrix(st.r), rtol=0, atol=1e-9)
        targets = [m.pose for _, m in got[f"/vfkit/R{arm}/target_pose"]]
        np.testing.assert_allclose([xyz(p.position) for p in targets], a[f"target{arm}"], rtol=0, atol=1e-12)
        assert all((p.orientation.x, p.orientation.w) == (0.0, 1.0) for p in targets)
        # the force fed back to each master, in the master frame
        wr = [m for _, m in got[f"/vfkit/master{arm}/wrench"]]
        assert wr[0].header.frame_id == "master"
        np.testing.assert_allclose([xyz(m.wrench.force) for m in wr], a[f"force{arm}"], rtol=0, atol=1e-12)
        assert not np.any([xyz(m.wrench.torque) for m in wr])
    assert np.abs(a["force2"]).max() > 0.0  # the forces compared are not all zero

    # distances: those the log saved beside it, and the guide error
    def series(topic: str) -> np.ndarray:
        return np.array([m.data for _, m in got[topic]])

    np.testing.assert_allclose(series("/vfkit/constraints/shaft_shaft/distance"), a["shaft_distance"], atol=1e-9)
    np.testing.assert_allclose(series("/vfkit/constraints/entry_sphere/R1/distance"), a["entry_distance1"], atol=1e-9)
    np.testing.assert_allclose(series("/vfkit/constraints/entry_sphere/R2/distance"), a["entry_distance2"], atol=1e-9)
    np.testing.assert_allclose(series("/vfkit/guidance/guide_error"), a["guide_error"], atol=1e-9)
    np.testing.assert_allclose(series("/vfkit/constraints/lvf/plane_min/distance"), a["axial_offset"], atol=1e-9)
    np.testing.assert_allclose(
        series("/vfkit/constraints/shaft_shaft/margin"), a["shaft_distance"] - preset.r_min_m, atol=1e-9
    )
    np.testing.assert_allclose(
        series("/vfkit/constraints/plane/R2/above/distance"), a["tip2"][:, 2] + 0.020, atol=1e-9
    )
    # ... and each equals what the preset's own constraint computes at the logged q
    ctrl = make_controller(preset, ws)
    vfi = [c for c in ctrl.constraints if isinstance(c, VFIConstraint)]
    assert {c.name for c in vfi} == {
        "entry_sphere.R1", "entry_sphere.R2", "shaft_shaft", "lvf.cylinder", "lvf.plane_min",
        "lvf.plane_max", "plane.R2.above",
    }
    for k in (0, 150, n - 1):
        states = (ws.robots[0].state(a["q"][k, :6]), ws.robots[1].state(a["q"][k, 6:]))
        for c in vfi:
            D = c.coefficients(states, a["t"][k])[0]
            base = "/vfkit/constraints/" + topic_token(c.name)
            d = series(base + "/distance")[k]
            assert d == pytest.approx(math.sqrt(D) if c.squared else D, abs=1e-9)
            assert max(0.0, -series(base + "/margin")[k]) == pytest.approx(c.violation(states, a["t"][k]), abs=1e-9)

    # metadata once, as the log's JSON; the master frame placed at the camera
    assert json.loads(got["/vfkit/meta"][0][1].data) == trial["meta"]
    tf = got["/tf_static"][0][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "master")
    r = tf.transform.rotation
    np.testing.assert_allclose(rotation_matrix(np.array([r.w, r.x, r.y, r.z])), trial["meta"]["camera_R"], atol=1e-12)


def test_the_embedded_schemas_decode_the_same_values(trial: dict[str, Any]) -> None:
    """The mcap package's reader with the ROS 2 decoder (it parses the schemas in the file)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(trial["out"], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        names = {s.name for s in summary.schemas.values()}
        assert names == set(msgs.DEFINITIONS)
        for c in summary.channels.values():
            assert c.metadata["topic_type_hash"] == msgs.TYPE_HASHES[summary.schemas[c.schema_id].name]
        by_topic = {c.topic: cid for cid, c in summary.channels.items()}
        assert summary.statistics.channel_message_counts[by_topic["/vfkit/joint_states"]] == 300
        pos, force = [], []
        for _, channel, _, m in reader.iter_decoded_messages(topics=["/vfkit/joint_states", "/vfkit/master2/wrench"]):
            if channel.topic == "/vfkit/joint_states":
                pos.append(m.position)
            else:
                force.append([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z])
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    np.testing.assert_allclose(pos, trial["a"]["q"], atol=1e-12)
    np.testing.assert_allclose(force, trial["a"]["force2"], atol=1e-12)
    assert meta["vfkit.export"]["source_log"] == "a3.npz"


def test_schemas_are_the_standard_ros2_definitions() -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    for store in (Stores.ROS2_HUMBLE, Stores.ROS2_JAZZY):
        ts = get_typestore(store)
        for name, text in msgs.DEFINITIONS.items():
            types = get_types_from_msg(text, name)
            assert name in types
            for tn, fields in types.items():
                assert fields == ts.fielddefs[tn], (store, tn)
            assert msgs.TYPE_HASHES[name] == ts.hash_rihs01(name)


def test_rate_and_start_time_from_the_command_line(trial: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = trial["a"]
    out = tmp_path / "sub" / "r.mcap"
    start = 1_700_000_000_123_456_789
    assert main(["export", str(trial["log"].with_suffix(".json")), "--to", str(out),
                 "--rate-hz", "100", "--start-time-ns", str(start)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rate_hz"] == 100.0 and summary["steps_exported"] == 30 and summary["steps_logged"] == 300
    assert summary["start_time_ns"] == start
    got, _ = read_rosbags(out)
    idx = np.arange(0, 300, 10)
    js = got["/vfkit/joint_states"]
    assert [tn for tn, _ in js] == (start + np.rint(a["t"][idx] * 1e9).astype(np.int64)).tolist()
    assert js[0][1].header.stamp.sec == 1_700_000_000 and js[0][1].header.stamp.nanosec == 123_456_789
    np.testing.assert_allclose([m.position for _, m in js], a["q"][idx], atol=1e-12)
    # the velocity is still the logged step's (not a difference over 10 ms)
    fd = (a["q"][idx + 1] - a["q"][idx]) / 1e-3
    np.testing.assert_allclose([m.velocity for _, m in js], fd, atol=1e-9)
    np.testing.assert_allclose([m.data for _, m in got["/vfkit/constraints/shaft_shaft/distance"]],
                               a["shaft_distance"][idx], atol=1e-9)
    assert len(got["/vfkit/meta"]) == 1 and got["/vfkit/meta"][0][0] == start
    assert out.stat().st_mode & 0o044  # readable by others, not the temp file's 0600


def test_a_log_without_q_is_exported_with_ik_and_shaft_orientations(trial: dict[str, Any], tmp_path: Path) -> None:
    from vfkit.viz.trial_log import load_trial_log

    a = {k: v for k, v in trial["a"].items() if k != "q"}
    log = tmp_path / "noq.npz"
    save_npz(log, a)
    log.with_suffix(".json").write_text(trial["log"].with_suffix(".json").read_text())
    s = export_mcap(log, tmp_path / "noq.mcap", rate_hz=100.0)
    assert "inverse kinematics" in s["topics"]["/vfkit/joint_states"]["source"]
    assert "shaft direction" in s["topics"]["/vfkit/R1/tooltip_pose"]["source"]
    got, _ = read_rosbags(tmp_path / "noq.mcap")
    tl = load_trial_log(log, ik_rate_hz=100.0)
    js = got["/vfkit/joint_states"]
    assert len(js) == len(tl.t)
    np.testing.assert_allclose([m.position for _, m in js], tl.q, atol=1e-12)
    idx = np.arange(0, 300, 10)
    for arm in (1, 2):
        poses = [m.pose for _, m in got[f"/vfkit/R{arm}/tooltip_pose"]]
        np.testing.assert_allclose([xyz(p.position) for p in poses], a[f"tip{arm}"][idx], atol=1e-12)
        for k, p in enumerate(poses):
            o = p.orientation
            R = rotation_matrix(np.array([o.w, o.x, o.y, o.z]))
            np.testing.assert_allclose(R[:, 2], a[f"l{arm}"][idx[k]], atol=1e-9)
    # the preset's own constraint needs the arms' states, which this log cannot give
    assert "plane.R2.above" in s["skipped"]


def test_a_log_of_t_and_q_only_gets_its_poses_by_forward_kinematics(trial: dict[str, Any], tmp_path: Path) -> None:
    from vfkit.viz.trial_log import save_trial_log

    a = trial["a"]
    log = tmp_path / "tq.npz"  # the render format: t, q, preset; no .json beside it
    save_trial_log(log, t=a["t"], q=a["q"], preset="A3")
    s = export_mcap(log, tmp_path / "tq.mcap")
    assert set(s["skipped"]) == {"/tf_static", "/vfkit/R1/target_pose", "/vfkit/R2/target_pose",
                                 "/vfkit/master1/wrench", "/vfkit/master2/wrench"}
    assert "forward kinematics" in s["topics"]["/vfkit/R2/tooltip_pose"]["source"]
    got, _ = read_rosbags(tmp_path / "tq.mcap")
    assert json.loads(got["/vfkit/meta"][0][1].data) == {}
    np.testing.assert_allclose([xyz(m.pose.position) for _, m in got["/vfkit/R2/tooltip_pose"]], a["tip2"], atol=1e-9)
    np.testing.assert_allclose([m.data for _, m in got["/vfkit/constraints/shaft_shaft/distance"]],
                               a["shaft_distance"], atol=1e-9)
    assert "/vfkit/constraints/plane/R2/above/distance" not in got  # the preset's floor is not in this log


def test_shaft_quaternion_puts_z_on_the_shaft() -> None:
    from vfkit.interop.mcap_export import shaft_quaternion

    rng = np.random.default_rng(3)
    l = rng.normal(size=(20, 3))
    l = np.vstack([l / np.linalg.norm(l, axis=1, keepdims=True), [[0, 0, 1.0], [0, 0, -1.0]]])
    for qv, lk in zip(shaft_quaternion(l), l):
        x, y, z, w = qv
        np.testing.assert_allclose(rotation_matrix(np.array([w, x, y, z]))[:, 2], lk, atol=1e-12)


def test_topic_tokens_are_valid_ros2_names() -> None:
    assert topic_token("entry_sphere.R1") == "entry_sphere/R1"
    assert topic_token("plane.R2.above") == "plane/R2/above"
    assert topic_token("entry_speed.R1.u+") == "entry_speed/R1/u_"
    assert topic_token("2nd.x-y") == "_2nd/x_y"
    for label in ("a..b", "é", "lvf.plane_min", "9"):
        assert ROS_TOPIC.match("/vfkit/constraints/" + topic_token(label)), label


def test_cdr_of_an_empty_sequence_and_strings_matches_rosbags() -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    data = msgs.JointStateEncoder(("a", "bcd"), frame_id="f")(1_500_000_000, [1.0, 2.0], [])
    m = ts.deserialize_cdr(data, "sensor_msgs/msg/JointState")
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (1, 500_000_000, "f")
    assert list(m.name) == ["a", "bcd"] and list(m.position) == [1.0, 2.0]
    assert len(m.velocity) == 0 and len(m.effort) == 0
    assert bytes(ts.serialize_cdr(m, "sensor_msgs/msg/JointState")) == data
    s = ts.deserialize_cdr(msgs.string_msg("µm ok"), "std_msgs/msg/String")
    assert s.data == "µm ok"


def test_a_failed_export_leaves_the_old_file(trial: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"old")
    calls = {"n": 0}
    real = msgs.float64_msg

    def failing(v: float) -> bytes:
        calls["n"] += 1
        if calls["n"] > 500:
            raise OSError("disk full")
        return real(v)

    monkeypatch.setattr(msgs, "float64_msg", failing)
    with pytest.raises(OSError, match="disk full"):
        export_mcap(trial["log"], out)
    assert calls["n"] > 500  # it failed half-way through the messages
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap"]  # no temporary file left


def test_bad_input_is_refused_with_a_clear_error(trial: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, out = trial["log"], tmp_path / "x.mcap"
    with pytest.raises(ConfigError, match="missing.npz") as e:
        export_mcap(tmp_path / "missing.npz", out)
    assert e.value.field == "LOG" and "an existing trial log" in e.value.allowed
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(InputFormatError, match="not a readable .npz"):
        export_mcap(junk, out)
    no_t = tmp_path / "no_t.npz"
    save_npz(no_t, {"x": np.zeros(3)})
    with pytest.raises(InputFormatError, match="array 't' is missing"):
        export_mcap(no_t, out)
    bad_tip = tmp_path / "bad_tip.npz"
    save_npz(bad_tip, {**trial["a"], "tip1": np.zeros((5, 3))})
    with pytest.raises(InputFormatError, match="array 'tip1' has shape"):
        export_mcap(bad_tip, out)
    with pytest.raises(ConfigError, match="1000 Hz") as e:
        export_mcap(log, out, rate_hz=5000.0)
    assert e.value.field == "rate_hz"
    for bad in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ConfigError) as e:
            export_mcap(log, out, rate_hz=bad)  # type: ignore[arg-type]
        assert e.value.field == "rate_hz"
    for text in ("fast", "0", "-5", "nan"):
        with pytest.raises(ConfigError, match="'all' for every logged step") as e:
            parse_rate(text)
        assert e.value.field == "--rate-hz" and e.value.value == text
    assert parse_rate("all") is None and parse_rate("250") == 250.0
    for text in ("-1", "1.5", "soon"):
        with pytest.raises(ConfigError, match="ns since the epoch"):
            parse_start(text)
    with pytest.raises(ConfigError, match="2\\*\\*31 s") as e:
        export_mcap(log, out, start_time_ns=2**31 * 10**9)
    assert e.value.field == "start_time_ns"
    with pytest.raises(ConfigError, match="ending in .mcap") as e:
        export_mcap(log, tmp_path / "x.bag")
    assert e.value.field == "out_path"
    assert not out.exists() and not (tmp_path / "x.bag").exists()
    # the command line: exit code 2 and the message, nothing written
    assert main(["export", str(log), "--to", str(out), "--rate-hz", "fast"]) == 2
    assert "--rate-hz = 'fast' is not allowed" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nope.npz"), "--to", str(out)]) == 2
    assert "LOG = " in capsys.readouterr().err
    assert not out.exists()


def test_help_names_defaults_and_units(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(Hz)" in text and "default: all, every logged step" in text
    assert "in ns since the Unix epoch" in text and "default: 0" in text
    assert "docs/export.md" in text


def test_the_exports_margin_topics_have_their_own_description(tmp_path):
    spec = TrialSpec(preset=get_preset("A3"), profile=naive_profiles(1)[0], seed=5, timeout_s=0.05,
                     log_path=str(tmp_path / "a3"))
    run_trial(spec)
    topics = export_mcap(tmp_path / "a3.npz", tmp_path / "a3.mcap")["topics"]
    bases = sorted({t.rsplit("/", 1)[0] for t in topics if t.startswith("/vfkit/constraints/")})
    assert "/vfkit/constraints/shaft_shaft" in bases
    for base in bases:
        d, m = topics[base + "/distance"]["source"], topics[base + "/margin"]["source"]
        assert d != m
        assert "distance (m)" in d and "margin (m): the signed room to its boundary" in m
