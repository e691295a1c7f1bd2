"""`vfkit ros2 run --record / --foxglove` (vfkit.ros2.telemetry), without DDS: the recording
of a live loop carries the channels `vfkit export` writes for the same data, with the same
values; a full buffer drops and counts cycles instead of making the loop wait; Foxglove gets
the same channels at the decimated rate over its WebSocket protocol."""

from __future__ import annotations

import asyncio
import functools
import json
import math
import struct
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from vfkit.errors import ConfigError
from vfkit.fileio import save_npz, write_json
from vfkit.interop.mcap_export import export_mcap
from vfkit.objectives import Pose
from vfkit.presets import get_preset, make_controller
from vfkit.ros2.telemetry import Telemetry, partial_path
from vfkit.teleop.master import default_camera
from vfkit.workspace import build_workspace


@functools.lru_cache(maxsize=1)
def _controller() -> tuple[Any, Any]:
    ws = build_workspace()
    return ws, make_controller(get_preset("A3"), ws)


def _cycles(n: int, dt: float = 1e-3) -> list[tuple[float, Any, Any, Any, Any, Any]]:
    """n cycles of a loop moving both arms slowly (q by explicit Euler of q_dot), with the
    controller's tooltip states, held targets and master forces of each."""
    ws, ctrl = _controller()
    out = []
    q = ws.q0.copy()
    for k in range(n):
        t = (k + 1) * dt
        q_dot = 0.05 * np.sin(np.arange(12) + 3.0 * t)
        st = ctrl.states(q)
        tg = [Pose(s.t + 1e-3, s.r.copy()) for s in st]
        f = (np.array([0.1, 0.0, -0.2]) * math.sin(t), np.array([0.0, 0.3, 0.1]))
        out.append((t, q.copy(), q_dot, st, tg, f))
        q = q + dt * q_dot
    return out


def _read(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, str], dict[str, dict[str, str]]]:
    """topic -> [(log time, message)] decoded by mcap-ros2-support from the embedded
    schemas; topic -> schema name; the metadata records."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, Any]]] = {}
    types: dict[str, str] = {}
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in r.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, msg))
            types[channel.topic] = schema.name
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    return out, types, meta


def test_the_recording_has_the_channels_and_values_of_vfkit_export(tmp_path: Path) -> None:
    ws = build_workspace()
    preset = get_preset("A3")
    out = tmp_path / "rec" / "live.mcap"
    tel = Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, record=out, record_rate_hz=None)
    tel.start()
    assert partial_path(out).is_file() and not out.exists()  # clearly partial while running
    cyc = _cycles(300)
    for c in cyc:
        tel.push(*c)
    summary = tel.close({"stops": "none"})
    assert summary["rows_written"] == 300 and summary["rows_dropped"] == 0
    assert out.is_file() and not partial_path(out).exists()
    live, types, meta = _read(out)
    assert meta["vfkit.ros2.record"]["rows_written"] == "300" and meta["vfkit.ros2.record"]["stops"] == "none"

    # the same cycles as a trial log, through vfkit export
    t = np.array([c[0] for c in cyc])
    log = {"t": t, "q": np.array([c[1] for c in cyc])}
    for i in (1, 2):
        log[f"tip{i}"] = np.array([c[3][i - 1].t for c in cyc])
        log[f"l{i}"] = np.array([c[3][i - 1].l for c in cyc])
        log[f"target{i}"] = np.array([c[4][i - 1].t for c in cyc])
        log[f"force{i}"] = np.array([c[5][i - 1] for c in cyc])
    save_npz(tmp_path / "log.npz", log)
    write_json(tmp_path / "log.json", {"preset": asdict(preset), "camera_R": default_camera(ws.suture_site).R})
    export_mcap(tmp_path / "log.npz", tmp_path / "exported.mcap", start_time_ns=tel.start_ns)
    exported, ex_types, _ = _read(tmp_path / "exported.mcap")
    assert types == ex_types  # the same topics with the same types
    assert json.loads(live["/vfkit/meta"][0][1].data)["source"] == "vfkit ros2 run"
    for topic, msgs in exported.items():
        if topic in ("/vfkit/meta", "/tf_static"):
            continue
        got = live[topic]
        assert [m[0] for m in got] == [m[0] for m in msgs], topic  # the same times, to the ns
        for k, ((_, a), (_, b)) in enumerate(zip(got, msgs)):
            if topic == "/vfkit/joint_states":
                assert a.name == b.name
                np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-15)
                # the commanded q_dot; export's forward difference of q is it to rounding (its
                # last step, without a successor, repeats the one before)
                if k < len(got) - 1:
                    np.testing.assert_allclose(a.velocity, b.velocity, rtol=0, atol=1e-9)
            elif hasattr(a, "pose"):
                p, r = a.pose.position, a.pose.orientation
                p2, r2 = b.pose.position, b.pose.orientation
                np.testing.assert_allclose([p.x, p.y, p.z], [p2.x, p2.y, p2.z], rtol=0, atol=1e-15)
                np.testing.assert_allclose([r.x, r.y, r.z, r.w], [r2.x, r2.y, r2.z, r2.w], rtol=0, atol=1e-12)
            elif hasattr(a, "wrench"):
                f, f2 = a.wrench.force, b.wrench.force
                assert (f.x, f.y, f.z) == (f2.x, f2.y, f2.z) and a.header.frame_id == b.header.frame_id
            else:
                assert a.data == pytest.approx(b.data, abs=1e-15), topic
    tf = live["/tf_static"][0][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("world", "master")


def test_a_full_buffer_drops_and_counts_cycles_instead_of_waiting(tmp_path: Path) -> None:
    ws = build_workspace()
    tel = Telemetry(workspace=ws, preset=get_preset("A3"), loop_rate_hz=1000.0, record=tmp_path / "x.mcap",
                    record_rate_hz=100.0)
    assert tel.every == 10 and tel.cap == 200  # 2 s of rows at 100 Hz
    _, q, q_dot, st, tg, f = _cycles(1)[0]
    for k in range(tel.every * (tel.cap + 20)):  # no writer running: the buffer fills
        tel.push((k + 1) * 1e-3, q, q_dot, st, tg, f)
    assert tel.dropped == 20
    tel.start()
    summary = tel.close()
    assert summary["rows_written"] == tel.cap and summary["rows_dropped"] == 20
    live, _, meta = _read(tmp_path / "x.mcap")
    assert len(live["/vfkit/joint_states"]) == tel.cap
    assert meta["vfkit.ros2.record"]["rows_dropped"] == "20"


def test_options_are_checked_before_the_loop_starts(tmp_path: Path) -> None:
    ws, preset = build_workspace(), get_preset("A3")
    with pytest.raises(ConfigError, match="--record"):
        Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, record=tmp_path / "x.bag")
    with pytest.raises(ConfigError, match="--record-rate-hz"):
        Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, record=tmp_path / "x.mcap", record_rate_hz=2000.0)
    with pytest.raises(ConfigError, match="--foxglove"):
        Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, foxglove_port=70000)
    first = Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, foxglove_port=0)
    first.start()
    try:
        port = first.port
        taken = Telemetry(workspace=ws, preset=preset, loop_rate_hz=1000.0, record=tmp_path / "y.mcap",
                          foxglove_port=port)
        with pytest.raises(ConfigError, match="a free TCP port"):
            taken.start()
        assert not list(tmp_path.iterdir())  # the file it had opened is gone
    finally:
        first.close()


EXPECTED_CHANNELS = {
    "/vfkit/meta", "/tf_static", "/vfkit/joint_states", "/vfkit/R1/tooltip_pose", "/vfkit/R2/tooltip_pose",
    "/vfkit/R1/target_pose", "/vfkit/R2/target_pose", "/vfkit/master1/wrench", "/vfkit/master2/wrench",
    "/vfkit/guidance/guide_error",
} | {f"/vfkit/constraints/{k}/distance" for k in ("shaft_shaft", "lvf/cylinder", "entry_sphere/R1")}


def test_foxglove_gets_the_same_channels_decimated(tmp_path: Path) -> None:
    pytest.importorskip("foxglove")
    websockets = pytest.importorskip("websockets")
    ws = build_workspace()
    tel = Telemetry(workspace=ws, preset=get_preset("A3"), loop_rate_hz=1000.0, foxglove_port=0,
                    foxglove_rate_hz=50.0)
    assert tel.every == 20  # the loop hands over only the cycles to stream
    tel.start()
    cyc = _cycles(1000)  # 1 s of the loop
    try:
        for c in cyc[:500]:
            tel.push(*c)

        async def client() -> tuple[dict[str, Any], list[bytes]]:
            async with websockets.connect(tel.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as c:
                channels: dict[str, Any] = {}
                data: list[bytes] = []
                deadline = asyncio.get_running_loop().time() + 10.0
                subscribed = False
                rest = iter(cyc[500:])
                # until three data messages came and every expected channel was advertised (the
                # server may advertise channels in several messages, some after the first data)
                while asyncio.get_running_loop().time() < deadline and (
                    len(data) < 3 or not EXPECTED_CHANNELS <= set(channels)
                ):
                    if subscribed:  # the rest of the loop, while a viewer watches
                        for cy in [x for _, x in zip(range(50), rest)]:
                            tel.push(*cy)
                    try:
                        m = await asyncio.wait_for(c.recv(), 0.05)
                    except TimeoutError:
                        continue
                    if isinstance(m, str):
                        op = json.loads(m)
                        if op["op"] == "advertise":
                            channels |= {ch["topic"]: ch for ch in op["channels"]}
                    elif isinstance(m, bytes) and m[:1] == b"\x01":
                        data.append(m)
                    if not subscribed and "/vfkit/joint_states" in channels:
                        sub = {"id": 7, "channelId": channels["/vfkit/joint_states"]["id"]}
                        await c.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
                        subscribed = True
                for cy in rest:
                    tel.push(*cy)
                return channels, data

        channels, data = asyncio.run(client())
    finally:
        summary = tel.close()
    assert EXPECTED_CHANNELS <= set(channels), sorted(channels)
    assert {f"/vfkit/constraints/{k}/distance" for k in ("shaft_shaft", "lvf/cylinder", "entry_sphere/R1")} <= set(channels)
    js = channels["/vfkit/joint_states"]
    assert (js["encoding"], js["schemaName"], js["schemaEncoding"]) == ("cdr", "sensor_msgs/msg/JointState", "ros2msg")
    assert data, "no message data reached the client"
    sub_id, = struct.unpack_from("<I", data[0], 1)
    assert sub_id == 7 and data[0][13:17] == b"\x00\x01\x00\x00"  # a CDR JointState follows the header
    # one row per 20 ms of loop time: 1 s of cycles -> 50 streamed
    assert summary["rows_streamed"] == 50 and summary["rows_dropped"] == 0, summary


def test_a_failing_writer_never_stops_the_loop_and_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from vfkit.interop import mcap_export

    calls = {"n": 0}
    real = mcap_export.BagWriter.write

    def failing(self: Any, streams: Any) -> Any:
        calls["n"] += 1
        if calls["n"] > 2:  # the set-up and the first rows went out, then the disk is full
            raise OSError(28, "No space left on device")
        return real(self, streams)

    monkeypatch.setattr(mcap_export.BagWriter, "write", failing)
    tel = Telemetry(workspace=build_workspace(), preset=get_preset("A3"), loop_rate_hz=1000.0,
                    record=tmp_path / "x.mcap", record_rate_hz=None)
    tel.start()
    cyc = _cycles(1)[0]
    def writer_took(what) -> None:
        t_end = time.monotonic() + 30.0
        while not what() and time.monotonic() < t_end:
            time.sleep(0.01)

    for k in range(300):
        tel.push((k + 1) * 1e-3, *cyc[1:])
        if k == 100:
            writer_took(lambda: tel.rows_written == 101)
        if k == 200:
            writer_took(lambda: tel.failed)  # the next batch: the disk is full
    summary = tel.close()
    assert "No space left on device" in summary["writer_error"]
    assert summary["rows_written"] == 101
    assert summary["rows_dropped"] == 99  # pushed after the failure: dropped, counted, no wait
    _, _, meta = _read(tmp_path / "x.mcap")  # what was written before is a readable bag
    assert "No space left" in meta["vfkit.ros2.record"]["writer_error"]
