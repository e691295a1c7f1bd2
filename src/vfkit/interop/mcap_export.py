"""A trial log as a ROS 2 bag in MCAP format (``vfkit export``; docs/export.md).

The file follows the MCAP ``ros2`` profile, as rosbag2's mcap storage plugin writes it:
schema encoding ``ros2msg`` (the standard message definitions embedded), message encoding
``cdr``, each channel's ``offered_qos_profiles`` in rosbag2's YAML, a Statistics record
and the summary indexes, so ``ros2 bag info`` / ``ros2 bag play`` and Foxglove read it.

Topics (SI units, frame "world" unless said; which ones a log gives depends on what it
holds, see docs/export.md):

* ``/vfkit/meta`` std_msgs/String: the log's JSON metadata, once, at the first time.
* ``/tf_static`` tf2_msgs/TFMessage: world -> "master" (the camera, whose axes are the
  masters' frame), once.
* ``/vfkit/joint_states`` sensor_msgs/JointState: R1_joint1..n1, R2_joint1..n2 in rad (n_i
  the joint count of arm i); the velocity is the forward difference of the logged q, which is
  the joint velocity the controller commanded at that step (the loop integrates q by
  explicit Euler).
* ``/vfkit/R{1,2}/tooltip_pose``, ``/vfkit/R{1,2}/target_pose`` geometry_msgs/PoseStamped.
* ``/vfkit/master{1,2}/wrench`` geometry_msgs/WrenchStamped: the force fed back (N).
* ``/vfkit/constraints/<label>/distance`` and ``.../margin`` std_msgs/Float64 (m), and
  ``/vfkit/guidance/guide_error`` (m).

Message times (log time, publish time and header stamp) are ``start_time_ns`` plus the
log's trial time ``t``; by default 0, so the bag starts at the epoch.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from vfkit.constraints import VFIConstraint, Zone
from vfkit.errors import ConfigError, InputFormatError
from vfkit.fileio import atomic_path, json_safe, numeric, read_json, read_npz
from vfkit.interop import ros2_messages as msgs
from vfkit.presets import PRESETS, Preset, build_constraint
from vfkit.quat import from_matrix
from vfkit.teleop.master import default_camera
from vfkit.teleop.metrics import guide_error_series, line_point_distances, segment_distances
from vfkit.viz.trial_log import load_trial_log
from vfkit.workspace import build_workspace

#: the joint names of /vfkit/joint_states for two VS050s, in the order of the log's q
#: (``joint_names(ws)`` for other arms)
JOINT_NAMES = tuple(f"R{arm}_joint{j}" for arm in (1, 2) for j in range(1, 7))


def joint_names(ws: Any) -> tuple[str, ...]:
    """R1_joint1..n1, R2_joint1..n2 for the workspace's arms."""
    return tuple(f"R{a + 1}_joint{j + 1}" for a, r in enumerate(ws.robots) for j in range(r.n))


def _cols(ws: Any, arm: int) -> slice:
    """The columns of arm ``arm`` (1-based) in the log's q."""
    n1 = ws.robots[0].n
    return slice(0, n1) if arm == 1 else slice(n1, n1 + ws.robots[1].n)
WORLD_FRAME = "world"
#: the masters' frame: the endoscope camera's axes (x image right, y image up, z toward
#: the operator), in which the fed-back forces are expressed
MASTER_FRAME = "master"

#: rmw's "infinite" duration as rosbag2 records it
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profiles_yaml(*, transient_local: bool = False) -> str:
    """One offered QoS profile in rosbag2's YAML (integer policies, as bags up to
    metadata version 8 and a bare MCAP file are read): reliable, keep last 10, volatile
    (or transient local, for the once-published topics), automatic liveliness."""
    durability = 1 if transient_local else 2  # RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL / _VOLATILE
    inf = f"\n    sec: {_INFINITE['sec']}\n    nsec: {_INFINITE['nsec']}"
    return (
        "- history: 1\n  depth: 10\n  reliability: 1\n"
        f"  durability: {durability}\n  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n"
        f"  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false"
    )


@dataclass
class _Stream:
    topic: str
    schema: str
    #: the time (ns) of each message; message i is ``encode(i, times_ns[i])``
    times_ns: np.ndarray
    encode: Callable[[int, int], bytes]  # (message number, stamp in ns) -> CDR bytes
    source: str
    latched: bool = False


def resolve_log_path(log_path: str | Path) -> Path:
    """The .npz of a trial log given as itself or as its .json sibling."""
    p = Path(log_path)
    if p.suffix == ".json" and p.with_suffix(".npz").is_file():
        return p.with_suffix(".npz")
    if not p.is_file():
        raise ConfigError("LOG", str(p), "an existing trial log (.npz, or the .json beside it)")
    return p


def select_samples(t: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """Indices of the logged samples to export: every one (``rate_hz`` None), else the first
    sample at or after each instant t0 + k / rate_hz (no interpolation: every exported value
    is a logged one)."""
    n = len(t)
    if rate_hz is None:
        return np.arange(n)
    step = float(np.median(np.diff(t)))
    log_rate = 1.0 / step
    if not rate_hz <= log_rate * (1.0 + 1e-9):
        raise ConfigError(
            "rate_hz", rate_hz, f"at most the log's step rate, {log_rate:g} Hz (or every logged step)"
        )
    period = 1.0 / rate_hz
    m = int(math.floor((t[-1] - t[0]) / period + 1e-9)) + 1
    grid = t[0] + np.arange(m) * period
    idx = np.searchsorted(t, grid - 1e-6 * step, side="left")
    return np.unique(idx[idx < n])


def check_rate(rate_hz: Any) -> float | None:
    if rate_hz is None:
        return None
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not math.isfinite(rate_hz):
        raise ConfigError("rate_hz", rate_hz, "a finite rate in Hz > 0, or None for every logged step")
    if rate_hz <= 0:
        raise ConfigError("rate_hz", rate_hz, "a rate in Hz > 0, or None for every logged step")
    return float(rate_hz)


def _read_meta(npz: Path) -> tuple[dict[str, Any], str | None]:
    js = npz.with_suffix(".json")
    if not js.is_file():
        return {}, None
    meta = read_json(js)  # a damaged file: one InputFormatError naming it
    if not isinstance(meta, dict):
        raise InputFormatError(str(js), 1, f"a JSON object is needed, not {type(meta).__name__}")
    return meta, js.name


def _freeze(v: Any) -> Any:
    return tuple(_freeze(x) for x in v) if isinstance(v, list) else v


def _preset(meta: dict[str, Any], name: str, where: str) -> Any:
    """The preset the trial ran: its full record in the metadata, else the named built-in."""
    rec = meta.get("preset")
    if not isinstance(rec, dict):
        return PRESETS[name]
    known = {f.name for f in fields(Preset)}
    kw = {k: v for k, v in rec.items() if k in known}
    if "constraints" in kw:
        kw["constraints"] = tuple(tuple(tuple(_freeze(x) for x in pair) for pair in spec)
                                  for spec in kw["constraints"] or ())
    try:
        return Preset(**kw)
    except ConfigError as exc:
        raise InputFormatError(where, 0, f"preset.{exc.field} = {exc.value!r}: {exc.allowed}") from None
    except TypeError as exc:
        raise InputFormatError(where, 0, f"preset: {exc}") from None


def _vectors(data: dict[str, np.ndarray], n: int, where: str) -> dict[str, np.ndarray]:
    """The (n, 3) columns of a vfkit.sim log that are there; a wrong shape is refused."""
    out: dict[str, np.ndarray] = {}
    for k in ("tip1", "tip2", "l1", "l2", "target1", "target2", "force1", "force2"):
        if k in data:
            a = numeric(data[k], k, Path(where))
            if a.shape != (n, 3):
                raise InputFormatError(where, 0, f"array '{k}' has shape {a.shape}, need ({n}, 3) like t")
            out[k] = a
    return out


def shaft_quaternion(l: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) whose z axis is the shaft direction ``l``: the
    shortest rotation taking world z to l (a half turn about world x when l = -z)."""
    l = l / np.linalg.norm(l, axis=1, keepdims=True)
    q = np.column_stack((-l[:, 1], l[:, 0], np.zeros(len(l)), 1.0 + l[:, 2]))
    flip = q[:, 3] < 1e-9
    q[flip] = (1.0, 0.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def fk_rotations(robot: Any, q: np.ndarray) -> np.ndarray:
    """(N, 4) tooltip-frame rotations (x, y, z, w) of one arm, by forward kinematics."""
    kin = robot.kinematics
    out = np.empty((len(q), 4))
    for k in range(len(q)):
        out[k] = msgs.quaternion_xyzw(kin.fkm(q[k]).vec8()[:4])
    return out


def built_in_distances(
    v: dict[str, np.ndarray], *, ws: Any, preset: Any
) -> list[tuple[str, np.ndarray, np.ndarray, str]]:
    """(label, distance m, margin m, what) of the fixtures' geometry, from the logged poses.

    ``distance`` is the quantity each constraint bounds (not squared), ``margin`` the signed
    clearance to its boundary: positive where the constraint is met, negative inside the
    forbidden side (no ``margin_mm`` allowance). Computed whether or not the preset
    enforced the constraint.
    """
    t1, l1, t2, l2 = v["tip1"], v["l1"], v["tip2"], v["l2"]
    L1 = ws.robots[0].instrument.length_m
    L2 = ws.robots[1].instrument.length_m
    out = []
    for i, (tip, l) in enumerate(((t1, l1), (t2, l2))):
        d = line_point_distances(tip, l, np.asarray(ws.entry_points[i], dtype=float))
        out.append((f"entry_sphere.R{i + 1}", d, preset.d_safe_rcm_m - d,
                    f"R{i + 1}'s shaft line to its entry point (at most d_safe_rcm)"))
    ss = segment_distances(t1 - L1 * l1, t1, t2 - L2 * l2, t2)
    out.append(("shaft_shaft", ss, ss - preset.r_min_m, "shaft centre-line segments (at least r_min)"))
    err, ax, rad = guide_error_series({"tip1": t1, "l1": l1, "tip2": t2}, preset.r_guide_m)
    out.append(("lvf.cylinder", rad, preset.r_max_m - rad, "R2's tooltip to R1's shaft line (at most r_max)"))
    out.append(("lvf.plane_min", ax, ax - preset.d_pi_min_m,
                "R2's tooltip offset along R1's shaft from R1's tooltip (at least d_pi_min)"))
    out.append(("lvf.plane_max", ax, preset.d_pi_max_m - ax,
                "R2's tooltip offset along R1's shaft from R1's tooltip (at most d_pi_max)"))
    return out


def extra_constraint_distances(
    preset: Any, ws: Any, q: np.ndarray | None, t: np.ndarray, skipped: dict[str, str]
) -> list[tuple[str, np.ndarray, np.ndarray, str]]:
    """Distances of the preset's own ``[[NAME.constraints]]`` (docs/extending.md), by each
    constraint's ``coefficients`` at the states of the logged q (sqrt for a squared one)."""
    out: list[tuple[str, np.ndarray, np.ndarray, str]] = []
    for i, spec in enumerate(preset.constraints):
        c = build_constraint(spec, ws, where=f"preset.constraints #{i + 1}")
        if not isinstance(c, VFIConstraint):
            skipped[c.name] = "not a vector-field inequality (no single distance)"
            continue
        if q is None:
            skipped[c.name] = "the log has no q (the constraint needs the arms' states)"
            continue
        dist = np.empty(len(t))
        bound = np.empty(len(t))
        for k in range(len(t)):
            states = (ws.robots[0].state(q[k, :6]), ws.robots[1].state(q[k, 6:]))
            D = float(c.coefficients(states, float(t[k]))[0])
            dist[k] = math.sqrt(max(D, 0.0)) if c.squared else D
            bound[k] = c.boundary(float(t[k]))[0]
        margin = dist - bound if c.zone is Zone.RESTRICTED else bound - dist
        out.append((c.name, dist, margin, f"{type(c).__name__} (registered constraint)"))
    return out


def topic_token(label: str) -> str:
    """A constraint label as part of a valid ROS 2 topic name: '.' nests ('lvf.cylinder' ->
    'lvf/cylinder'); characters other than letters, digits and '_' become '_'; a token
    that starts with a digit gets a leading '_'."""
    tokens = []
    for tok in label.split("."):
        tok = "".join(ch if (ch.isascii() and ch.isalnum()) or ch == "_" else "_" for ch in tok) or "_"
        tokens.append("_" + tok if tok[0].isdigit() else tok)
    return "/".join(tokens)


def _ns(start_time_ns: int, t: np.ndarray) -> np.ndarray:
    return start_time_ns + np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def _check_start(start_time_ns: Any, t_first: float, t_last: float) -> int:
    """``start_time_ns`` checked: the bag's times, start + t, must be >= 0 and end before
    2**31 s (the seconds of builtin_interfaces/Time are an int32)."""
    allowed = "an integer number of ns such that start + t is >= 0 and < 2**31 s for every logged t"
    if isinstance(start_time_ns, bool) or not isinstance(start_time_ns, int | np.integer):
        raise ConfigError("start_time_ns", start_time_ns, allowed)
    start = int(start_time_ns)
    if start + round(t_first * 1e9) < 0 or start + round(t_last * 1e9) >= 2**31 * 1_000_000_000:
        raise ConfigError("start_time_ns", start_time_ns, f"{allowed} (t = {t_first:g} .. {t_last:g} s)")
    return start


def make_readable(path: Path) -> None:
    """Give the bag the permissions of a file opened normally (0666 less the umask), not
    the 0600 of the temporary file it was written as: it is meant to be shared."""
    import os

    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def _velocity(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Forward difference (q[k+1] - q[k]) / (t[k+1] - t[k]); the last row repeats the one before."""
    v = np.empty_like(q)
    v[:-1] = np.diff(q, axis=0) / np.diff(t)[:, None]
    v[-1] = v[-2]
    return v


def export_mcap(
    log_path: str | Path,
    out_path: str | Path,
    *,
    rate_hz: float | None = None,
    start_time_ns: int = 0,
) -> dict[str, Any]:
    """Write the trial log ``log_path`` (.npz, or its .json) as the ROS 2 bag ``out_path``
    (one MCAP file, written to a temporary file and renamed: a failure leaves no file).

    ``rate_hz``: export the first logged sample at or after every 1/rate_hz s (None: every
    logged step). ``start_time_ns``: the time of the log's t = 0 in the bag (ns since the
    epoch). Returns a summary: topics with their types, message counts and sources, and
    what the log did not allow to export (``skipped``). See docs/export.md.
    """
    rate = check_rate(rate_hz)
    out = Path(out_path)
    if out.suffix != ".mcap":
        raise ConfigError(
            "out_path", str(out), "a file name ending in .mcap (rosbag2 picks its storage by it)"
        )
    src = resolve_log_path(log_path)
    if out.resolve() == src.resolve():
        raise ConfigError("out_path", str(out), "a file other than the log")
    # t first: a bad rate is refused before any inverse kinematics runs; a damaged file is
    # refused here in one line (read_npz), a readable one without t by load_trial_log
    has_q, t_log = _read_times(src, rate)
    tl = load_trial_log(src, ik_rate_hz=rate or 50.0)
    assert t_log is not None  # load_trial_log refuses a file without a readable t
    idx = select_samples(t_log, rate)
    where = str(src)
    meta, meta_name = _read_meta(src)
    ws = tl.workspace if tl.workspace is not None else build_workspace()
    preset = _preset(meta, tl.preset, where=str(src.with_suffix(".json")))
    n = len(t_log)
    vec = _vectors(tl.extra, n, where)
    t_sel = t_log[idx]
    start = _check_start(start_time_ns, float(t_log[0]), float(t_log[-1]))
    ns = _ns(start, t_sel)
    q_log = tl.q if has_q else None
    q_sel = q_log[idx] if q_log is not None else None
    v = {k: a[idx] for k, a in vec.items()}
    fk_poses = _tooltips_from_q(ws, q_sel, v)  # arms whose tooltip and shaft come from q
    skipped: dict[str, str] = {}
    streams: list[_Stream] = []

    # metadata and the master frame, once at the first time ---------------------------
    first = ns[:1]
    streams.append(meta_stream(first, meta, f"{meta_name or 'no metadata file: {}'}"))
    streams += tf_static_streams(first, ws, meta.get("camera_R"), skipped)

    # joint states ---------------------------------------------------------------------
    js_source = _joint_state_source(has_q, rate)
    if has_q:
        assert q_log is not None and q_sel is not None
        streams.append(joint_state_stream(ns, ws, q_sel, _velocity(q_log, t_log)[idx], js_source))
    else:
        streams.append(joint_state_stream(_ns(start, tl.t), ws, tl.q, _velocity(tl.q, tl.t), js_source))

    # tooltip and target poses, master forces, distances --------------------------------
    rots = {arm: tooltip_rotations(ws, arm, q_sel, v) for arm in (1, 2)}
    streams += pose_streams(ns, v, rots, fk_poses, skipped)
    streams += wrench_streams(ns, v, skipped)
    streams += distance_streams(ns, v, ws=ws, preset=preset, q=q_sel, t=t_sel, skipped=skipped,
                                fk_poses=bool(fk_poses))

    # write, in time order (rosbag2 plays in file order) ------------------------------
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as fh:
            w = BagWriter(fh)
            n_msgs, t_min, t_max = w.write(streams)
            w.finish({"vfkit.export": {
                "source_log": src.name,
                "rate_hz": "every logged step" if rate is None else f"{rate:g}",
                "start_time_ns": str(start),
                "joint_states": js_source,
                "docs": "docs/export.md",
            }})
        make_readable(tmp)
    return {
        "log": str(src),
        "out": str(out),
        "messages": n_msgs,
        "start_time_ns": t_min,
        "end_time_ns": t_max,
        "rate_hz": rate,
        "log_rate_hz": float(1.0 / np.median(np.diff(t_log))),
        "steps_logged": n,
        "steps_exported": int(len(idx)),
        "topics": {s.topic: {"type": s.schema, "messages": int(len(s.times_ns)), "source": s.source}
                   for s in streams},
        "skipped": skipped,
    }


def _read_times(src: Path, rate: float | None) -> tuple[bool, np.ndarray | None]:
    """(whether the log has q, its t or None): t first, so a bad rate is refused before any
    inverse kinematics runs; a damaged file is refused here in one line (read_npz)."""
    arrays = read_npz(src)
    has_q = "q" in arrays
    t_log = numeric(arrays["t"], "t", src).ravel() if "t" in arrays else None
    del arrays
    if t_log is not None:
        if len(t_log) < 2 or not np.all(np.diff(t_log) > 0):
            raise InputFormatError(str(src), 0, "t must have two samples or more and increase strictly")
        select_samples(t_log, rate)
    return has_q, t_log


def _tooltips_from_q(ws: Any, q_sel: np.ndarray | None, v: dict[str, np.ndarray]) -> list[int]:
    """Each arm's tooltip and shaft direction from q where the log has none (a log of t and q
    only), into ``v``; returns those arms."""
    fk_poses = []  # arms whose tooltip and shaft direction come from q (a log of t and q only)
    if q_sel is not None:
        for arm in (1, 2):
            if f"tip{arm}" not in v or f"l{arm}" not in v:
                robot = ws.robots[arm - 1]
                states = [robot.state(qk) for qk in q_sel[:, _cols(ws, arm)]]
                v[f"tip{arm}"] = np.array([st.t for st in states])
                v[f"l{arm}"] = np.array([st.l for st in states])
                fk_poses.append(arm)
    return fk_poses


def _joint_state_source(has_q: bool, rate: float | None) -> str:
    """Where /joint_states comes from: the logged q, or inverse kinematics of the tooltips."""
    if has_q:
        return "q as logged; velocity: forward difference of the logged q (the commanded q_dot)"
    return (f"q recovered by inverse kinematics at {rate or 50.0:g} Hz from the logged tooltips "
            "and shaft directions (vfkit.viz.trial_log); velocity: forward difference")

# ---------------------------------------------------------------------------------------
# the channels, as streams of messages (also what ``vfkit ros2 run --record/--foxglove``
# writes from the live loop: vfkit.ros2.telemetry)
# ---------------------------------------------------------------------------------------
def meta_stream(first_ns: np.ndarray, meta: dict[str, Any], source: str) -> _Stream:
    """``/vfkit/meta``: the metadata as standard JSON, once (latched)."""
    meta_text = json.dumps(json_safe(meta), separators=(",", ":"), allow_nan=False)  # standard JSON
    return _Stream("/vfkit/meta", "std_msgs/msg/String", first_ns,
                   lambda i, s: msgs.string_msg(meta_text), source, latched=True)


def tf_static_streams(first_ns: np.ndarray, ws: Any, cam_R: Any, skipped: dict[str, str]) -> list[_Stream]:
    """``/tf_static`` world -> master, once, when ``cam_R`` is the simulation's default
    camera (else nothing, and why in ``skipped``)."""
    if cam_R is None:
        skipped["/tf_static"] = "the metadata has no camera_R"
        return []

    cam = default_camera(ws.suture_site)
    if not np.allclose(cam.R, np.asarray(cam_R, dtype=float), atol=1e-12):
        skipped["/tf_static"] = "the logged camera_R is not the simulation's default camera"
        return []
    tf = (WORLD_FRAME, MASTER_FRAME, cam.position.tolist(), msgs.quaternion_xyzw(from_matrix(cam.R)))
    return [_Stream("/tf_static", "tf2_msgs/msg/TFMessage", first_ns,
                    lambda i, s: msgs.tf_message(s, [tf]),
                    "world -> master: the simulation's endoscope camera", latched=True)]


def joint_state_stream(ns: np.ndarray, ws: Any, q: np.ndarray, vel: np.ndarray, source: str) -> _Stream:
    """``/vfkit/joint_states``: q (rad) and the joint velocity (rad/s) of each sample."""
    js_enc = msgs.JointStateEncoder(joint_names(ws))
    return _Stream("/vfkit/joint_states", "sensor_msgs/msg/JointState", ns,
                   lambda i, s: js_enc(s, q[i].tolist(), vel[i].tolist()), source)


def tooltip_rotations(ws: Any, arm: int, q: np.ndarray | None, v: dict[str, np.ndarray]
                      ) -> tuple[np.ndarray | None, str]:
    """(N, 4) tooltip rotations (x, y, z, w) of ``arm`` and where they come from: forward
    kinematics of q, else the shaft direction ``l<arm>``, else None."""
    if q is not None:
        return fk_rotations(ws.robots[arm - 1], q[:, _cols(ws, arm)]), "forward kinematics of the logged q"
    if f"l{arm}" in v:
        return (shaft_quaternion(v[f"l{arm}"]),
                "z axis = the logged shaft direction (shortest rotation from world z)")
    return None, ""


def pose_streams(ns: np.ndarray, v: dict[str, np.ndarray], rots: dict[int, tuple[np.ndarray | None, str]],
                 fk_poses: Any, skipped: dict[str, str]) -> list[_Stream]:
    """``/vfkit/R{1,2}/tooltip_pose`` (``tip<arm>`` and ``rots[arm]``) and ``.../target_pose``
    (``target<arm>``, identity orientation); ``fk_poses``: the arms whose tips are by FK."""
    pose = msgs.PoseStampedEncoder(WORLD_FRAME)
    streams = []
    for arm in (1, 2):
        rot, rot_source = rots[arm]
        tip = v.get(f"tip{arm}")
        pos_source = "position: " + (
            "forward kinematics of the logged q" if arm in fk_poses else f"logged tip{arm}"
        )
        if tip is None or rot is None:
            skipped[f"/vfkit/R{arm}/tooltip_pose"] = "the log has neither q nor tip/shaft direction"
        else:
            streams.append(_Stream(
                f"/vfkit/R{arm}/tooltip_pose", "geometry_msgs/msg/PoseStamped", ns,
                (lambda p, r: lambda i, s: pose(s, p[i].tolist(), r[i].tolist()))(tip, rot),
                f"{pos_source}; orientation: {rot_source}",
            ))
        target = v.get(f"target{arm}")
        if target is None:
            skipped[f"/vfkit/R{arm}/target_pose"] = f"the log has no target{arm}"
        else:
            streams.append(_Stream(
                f"/vfkit/R{arm}/target_pose", "geometry_msgs/msg/PoseStamped", ns,
                (lambda p: lambda i, s: pose(s, p[i].tolist(), (0.0, 0.0, 0.0, 1.0)))(target),
                f"position: logged target{arm}; orientation: not logged (identity)",
            ))
    return streams


def wrench_streams(ns: np.ndarray, v: dict[str, np.ndarray], skipped: dict[str, str]) -> list[_Stream]:
    """``/vfkit/master{1,2}/wrench``: ``force<m>`` (N, master frame), torque 0."""
    wrench = msgs.WrenchStampedEncoder(MASTER_FRAME)
    streams = []
    for m in (1, 2):
        f = v.get(f"force{m}")
        if f is None:
            skipped[f"/vfkit/master{m}/wrench"] = f"the log has no force{m}"
            continue
        streams.append(_Stream(
            f"/vfkit/master{m}/wrench", "geometry_msgs/msg/WrenchStamped", ns,
            (lambda a: lambda i, s: wrench(s, a[i].tolist(), (0.0, 0.0, 0.0)))(f),
            f"force: logged force{m} (N, master frame); torque: none fed back (0)",
        ))
    return streams


def distance_streams(ns: np.ndarray, v: dict[str, np.ndarray], *, ws: Any, preset: Any,
                     q: np.ndarray | None, t: np.ndarray, skipped: dict[str, str],
                     fk_poses: bool = False) -> list[_Stream]:
    """``/vfkit/guidance/guide_error`` and every constraint's ``/vfkit/constraints/<label>/
    distance`` and ``.../margin`` (the built-in fixtures from the tooltips and shafts, the
    preset's own constraints from q)."""
    streams = []
    series: list[tuple[str, np.ndarray, np.ndarray, str]] = []
    if all(k in v for k in ("tip1", "l1", "tip2", "l2")):
        series = built_in_distances(v, ws=ws, preset=preset)
        err = guide_error_series(v, preset.r_guide_m)[0]
        streams.append(_Stream("/vfkit/guidance/guide_error", "std_msgs/msg/Float64", ns,
                               (lambda a: lambda i, s: msgs.float64_msg(float(a[i])))(err),
                               "R2's tooltip to the guide cylinder about R1's shaft (signed radial error)"))
    else:
        skipped["/vfkit/constraints"] = "the log has no tip1, l1, tip2, l2"
    series += extra_constraint_distances(preset, ws, q, t, skipped)
    seen: set[str] = set()
    fk_note = " (tooltips and shafts by forward kinematics of the logged q)" if fk_poses else ""
    for label, dist, margin, what in series:
        base = f"/vfkit/constraints/{topic_token(label)}"
        if base in seen:
            skipped[label] = f"its topic {base} is taken by another constraint"
            continue
        seen.add(base)
        descriptions = (
            f"{label} distance (m): {what}",
            f"{label} margin (m): the signed room to its boundary, > 0 where the constraint is met, "
            f"< 0 crossed by that much (no margin_mm allowance); its distance: {what}",
        )
        for name, arr, text in (("distance", dist, descriptions[0]), ("margin", margin, descriptions[1])):
            streams.append(_Stream(f"{base}/{name}", "std_msgs/msg/Float64", ns,
                                   (lambda a: lambda i, s: msgs.float64_msg(float(a[i])))(arr),
                                   f"{text}{fk_note}"))
    return streams


def time_order(streams: list[_Stream]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(stream index, message index, time ns) of every message, in time order, the
    streams' order within one time (all topics of one step together)."""
    t_all = np.concatenate([s.times_ns for s in streams])
    s_all = np.concatenate([np.full(len(s.times_ns), k) for k, s in enumerate(streams)])
    i_all = np.concatenate([np.arange(len(s.times_ns)) for s in streams])
    order = np.lexsort((s_all, t_all))
    return s_all[order], i_all[order], t_all[order]


class BagWriter:
    """An MCAP file in the ``ros2`` profile, as ``vfkit export`` writes it: each schema and
    channel registered once (by type and topic), messages written in time order with a
    sequence number per channel, a metadata record, then the summary.

    ``write`` may be called many times (the live recorder writes batch after batch)."""

    def __init__(self, fh: Any) -> None:
        from importlib.metadata import version

        from mcap.writer import CompressionType, Writer

        self._w = Writer(fh, compression=CompressionType.ZSTD)
        self._w.start(profile="ros2", library=f"vfkit {version('vfkit')}, mcap {version('mcap')}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sent: dict[int, int] = {}
        self.messages = 0

    def channel(self, s: _Stream) -> int:
        """The channel of ``s``'s topic (registered, with its schema, the first time)."""
        ch = self._channels.get(s.topic)
        if ch is None:
            if s.schema not in self._schemas:
                self._schemas[s.schema] = self._w.register_schema(
                    s.schema, "ros2msg", msgs.DEFINITIONS[s.schema].encode("utf-8")
                )
            ch = self._channels[s.topic] = self._w.register_channel(
                s.topic, "cdr", self._schemas[s.schema],
                {
                    "offered_qos_profiles": qos_profiles_yaml(transient_local=s.latched),
                    "topic_type_hash": msgs.TYPE_HASHES[s.schema],
                },
            )
            self._sent[ch] = 0
        return ch

    def write(self, streams: list[_Stream]) -> tuple[int, int, int]:
        """Every message of ``streams``, in time order; (messages, first ns, last ns)."""
        streams = [s for s in streams if len(s.times_ns)]
        if not streams:
            return 0, 0, 0
        channels = [self.channel(s) for s in streams]
        base = [self._sent[ch] for ch in channels]
        s_ord, i_ord, t_ord = time_order(streams)
        for sn, i, stamp in zip(s_ord.tolist(), i_ord.tolist(), t_ord.tolist()):
            self._w.add_message(channels[sn], log_time=stamp, data=streams[sn].encode(i, stamp),
                                publish_time=stamp, sequence=base[sn] + i)
        for s, ch in zip(streams, channels):
            self._sent[ch] += len(s.times_ns)
        self.messages += len(t_ord)
        return len(t_ord), int(t_ord[0]), int(t_ord[-1])

    def finish(self, metadata: dict[str, dict[str, str]]) -> None:
        """The metadata records, then the summary section and footer: the file is complete."""
        for name, data in metadata.items():
            self._w.add_metadata(name, data)
        self._w.finish()
