"""`vfkit simulate --master-bag`: master poses and clutches from ROS 2 bags (rosbag2 folders
in MCAP and sqlite3, a bare .mcap file, written here with rosbags' writer and the mcap
package) read as the same recording a CSV of the same poses gives, and the simulation of
both the same; damaged or mismatched bags refused in one line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from vfkit.errors import InputFormatError  # noqa: E402
from vfkit.interop.bag_masters import read_master_bag  # noqa: E402
from vfkit.sim.master_csv import REQUIRED, read_master_csv  # noqa: E402

TS = get_typestore(Stores.LATEST)
POSES = ["/MTML/measured_cp", "/MTMR/measured_cp"]
BUTTONS = ["/MTML/buttons", "/MTMR/buttons"]
T0_NS = 1_766_000_000_123_000_000


def _trajectory(rng: np.random.Generator, n: int):
    """n samples 1 ms apart: random-walk positions (m), random unit quaternions drifting,
    clutches pressed in random stretches."""
    pos = np.cumsum(rng.normal(0, 2e-5, (2, n, 3)), axis=1) + rng.normal(0, 0.05, (2, 1, 3))
    q = rng.normal(0, 1, (2, 1, 4)) + np.cumsum(rng.normal(0, 2e-3, (2, n, 4)), axis=1)
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    clutch = np.zeros((2, n), dtype=bool)
    for i in range(2):
        a = int(rng.integers(n // 4, n // 2))
        clutch[i, a: a + int(rng.integers(5, n // 4))] = True
    return pos, q, clutch


def _csv(path, pos, q, clutch):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(REQUIRED) + ["m1_clutch", "m2_clutch"])
        for k in range(pos.shape[1]):
            row = [f"{k * 1e-3:.3f}"]
            for i in range(2):
                row += [repr(float(x)) for x in pos[i, k]] + [repr(float(x)) for x in q[i, k]]
            w.writerow(row + [int(clutch[0, k]), int(clutch[1, k])])


def _pose_msg(p, q, stamp_ns):
    M = TS.types
    return M["geometry_msgs/msg/PoseStamped"](
        header=M["std_msgs/msg/Header"](
            stamp=M["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id="mtm"),
        pose=M["geometry_msgs/msg/Pose"](
            position=M["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
            orientation=M["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
        ),
    )


def _joy(pressed, stamp_ns):
    M = TS.types
    return M["sensor_msgs/msg/Joy"](
        header=M["std_msgs/msg/Header"](
            stamp=M["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=""),
        axes=np.zeros(0, dtype=np.float32), buttons=np.array([int(pressed)], dtype=np.int32),
    )


def _messages(pos, q, clutch):
    """(topic, type, log time ns, CDR bytes) as a CRTK device publishes: both poses every
    ms, the buttons when they change (and at the start)."""
    out = []
    for k in range(pos.shape[1]):
        t = T0_NS + k * 1_000_000
        for i in range(2):
            raw = TS.serialize_cdr(_pose_msg(pos[i, k], q[i, k], t), "geometry_msgs/msg/PoseStamped")
            out.append((POSES[i], "geometry_msgs/msg/PoseStamped", t, raw))
            if k == 0 or clutch[i, k] != clutch[i, k - 1]:
                out.append((BUTTONS[i], "sensor_msgs/msg/Joy", t, TS.serialize_cdr(_joy(clutch[i, k], t), "sensor_msgs/msg/Joy")))
    return out


def _rosbag2(path, msgs, plugin):
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, raw in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=TS)
            w.write(conns[topic], t, raw)


def _bare_mcap(path, msgs):
    from mcap.writer import Writer as McapWriter

    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2")
        schemas, chans = {}, {}
        for topic, typ, t, raw in msgs:
            if typ not in schemas:
                schemas[typ] = w.register_schema(name=typ, encoding="ros2msg", data=b"")
            if topic not in chans:
                chans[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=schemas[typ])
            w.add_message(channel_id=chans[topic], log_time=t, publish_time=t, data=raw)
        w.finish()


@pytest.mark.parametrize("seed", [3, 41])
def test_bags_in_mcap_and_sqlite3_read_as_the_csv_of_the_same_poses(tmp_path, seed):
    rng = np.random.default_rng(seed)
    pos, q, clutch = _trajectory(rng, int(rng.integers(200, 400)))
    _csv(tmp_path / "m.csv", pos, q, clutch)
    want = read_master_csv(tmp_path / "m.csv")
    msgs = _messages(pos, q, clutch)
    _rosbag2(tmp_path / "bag_mcap", msgs, StoragePlugin.MCAP)
    _rosbag2(tmp_path / "bag_sqlite", msgs, StoragePlugin.SQLITE3)
    _bare_mcap(tmp_path / "bare.mcap", msgs)
    db3 = next((tmp_path / "bag_sqlite").glob("*.db3"))
    for bag in (tmp_path / "bag_mcap", tmp_path / "bag_sqlite", tmp_path / "bare.mcap", db3):
        got = read_master_bag(bag, pose_topics=POSES, button_topics=BUTTONS)
        np.testing.assert_allclose(got.t, want.t, atol=1e-9, err_msg=str(bag))
        np.testing.assert_allclose(got.position, want.position, atol=1e-15, err_msg=str(bag))
        np.testing.assert_allclose(got.orientation, want.orientation, atol=1e-15, err_msg=str(bag))
        assert (got.clutch == want.clutch).all(), bag
    # without button topics: no clutch
    assert not read_master_bag(tmp_path / "bare.mcap", pose_topics=POSES).clutch.any()


def test_simulate_master_bag_equals_master_csv_and_refuses_bad_bags_in_one_line(tmp_path, capsys):
    from vfkit.cli import main

    rng = np.random.default_rng(7)
    pos, q, clutch = _trajectory(rng, 150)
    _csv(tmp_path / "m.csv", pos, q, clutch)
    msgs = _messages(pos, q, clutch)
    _rosbag2(tmp_path / "bag", msgs, StoragePlugin.MCAP)
    cli = ["simulate", "--preset", "A3"]
    assert main(cli + ["--master-csv", str(tmp_path / "m.csv"), "--out", str(tmp_path / "a")]) == 0
    ma = json.loads(capsys.readouterr().out)
    assert main(cli + ["--master-bag", str(tmp_path / "bag"), "--pose-topics", ",".join(POSES),
                       "--button-topics", ",".join(BUTTONS), "--out", str(tmp_path / "b")]) == 0
    mb = json.loads(capsys.readouterr().out)
    for k in ("duration_s", "min_shaft_distance_mm", "mean_error_mm", "max_rcm_distance_mm", "rows"):
        assert ma[k] == mb[k], k
    la, lb = np.load(tmp_path / "a" / "trial.npz"), np.load(tmp_path / "b" / "trial.npz")
    assert set(la.files) == set(lb.files)
    for k in la.files:
        np.testing.assert_array_equal(la[k], lb[k], err_msg=k)
    # refused in one line, exit 2: a topic not in the bag, a wrong type, one topic, NaN, no bag
    bad_q = q.copy()
    bad_q[1, 40] = np.nan
    _rosbag2(tmp_path / "nan", _messages(pos, bad_q, clutch), StoragePlugin.SQLITE3)
    cases = [
        (["--master-bag", str(tmp_path / "bag"), "--pose-topics", "/MTML/measured_cp,/nope"], "no topic /nope"),
        (["--master-bag", str(tmp_path / "bag"), "--pose-topics", f"{POSES[0]},{BUTTONS[1]}"], "not one of"),
        (["--master-bag", str(tmp_path / "bag"), "--pose-topics", POSES[0]], "--pose-topics"),
        (["--master-bag", str(tmp_path / "nan"), "--pose-topics", ",".join(POSES)], "not finite"),
        (["--master-bag", str(tmp_path / "none"), "--pose-topics", ",".join(POSES)], "no such bag"),
        (["--master-bag", str(tmp_path / "bag"), "--master-csv", str(tmp_path / "m.csv"),
          "--pose-topics", ",".join(POSES)], "exactly one"),
    ]
    for args, text in cases:
        rc = main(cli + args + ["--out", str(tmp_path / "x")])
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and text in lines[0] and "Traceback" not in err, (args, err)


def test_bag_reader_refuses_non_unit_quaternions_naming_the_message(tmp_path):
    rng = np.random.default_rng(11)
    pos, q, clutch = _trajectory(rng, 50)
    q[0, 10] *= 1.01
    _rosbag2(tmp_path / "b", _messages(pos, q, clutch), StoragePlugin.MCAP)
    with pytest.raises(InputFormatError, match=r"on /MTML/measured_cp: quaternion norm 1\.01"):
        read_master_bag(tmp_path / "b", pose_topics=POSES)
