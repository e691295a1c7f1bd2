"""`vfkit demo`: the live browser demo (viser).

Two transform-control handles are the masters (one clutch toggle each); their relative motion
is mapped to the slaves with motion scaling (``vfkit.teleop.RelativeMapping``, 1/2 in the
presets) in the endoscope camera frame. The controller runs in its own process
(``vfkit.viz.control_process``: a thread of the web server's process cannot hold 1 kHz
against the server's GIL use) at a fixed 1 kHz, warmed up before its clock starts; a step
that ends after its deadline counts as late and a loop more than a period behind skips
releases. The scene is sent to the browser at about 30 Hz, whatever the browser's frame
rate. Forces on the masters are the Cartesian impedance feedback of
``vfkit.teleop.ForceFeedback``; a browser cannot push the hand, so they are drawn as arrows
and given in newtons.

Every master can also be moved with the "master offset" number inputs (mm, world axes), so
the demo (and its end-to-end test) can be driven without dragging a 3D gizmo.
``--replay LOG`` plays a logged trial with a time slider instead.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import viser

from vfkit.errors import ConfigError
from vfkit.mjscene import GROUP_COLLISION_ONLY, Scene, build_scene
from vfkit.presets import Preset, get_preset, make_controller
from vfkit.procs import end_process
from vfkit.quat import Array, from_matrix
from vfkit.teleop import default_camera
from vfkit.viz import control_process as cp
from vfkit.viz.overlay import build_overlay
from vfkit.viz.trial_log import TrialLog, load_trial_log
from vfkit.web import TOKEN_PATH, Guard, ViserWriter, check_bind, display_address, new_token, start_viser
from vfkit.workspace import Workspace, build_workspace

DT = 1e-3
SCENE_HZ = 30.0
#: the conditions the demo offers by default (A3_ANATOMY: A3 with the thorax mesh kept out)
CONDITIONS = ("A1", "A2", "A3", "A3_ANATOMY")
#: master handles start this far from the tooltips (world m), on each arm's side
HANDLE_OFFSETS = (np.array([-0.03, -0.02, 0.02]), np.array([0.03, -0.02, 0.02]))
FORCE_ARROW_M_PER_N = 0.01
#: depth cues: each tooltip's drop line (straight down, world -z) to the tissue below it (the
#: thorax wall and ribs, MuJoCo geom group 1) and a disc lying on the tissue at its foot, both
#: coloured by the height from red (at the tissue) through yellow to green (DROP_FAR_M and up)
DROP_FAR_M = 0.02
DROP_GROUPS = np.array([0, 1, 0, 0, 0, 0], dtype=np.uint8)
#: the overview's camera (world m): from the front, above, and to the right (the endoscope's
#: viewing direction and this one's are ~60 degrees apart: a depth the endoscope cannot see
#: is seen across this view)
OVERVIEW_CAMERA = {"position": (0.20, -0.17, 0.16), "look_at": (0.0, 0.0, 0.01), "up": (0.0, 0.0, 1.0)}


# ---------------------------------------------------------------------------------------
# meshes of MuJoCo geoms
# ---------------------------------------------------------------------------------------
def _uv_sphere(n: int = 12) -> tuple[Array, np.ndarray]:
    th = np.linspace(0, np.pi, n + 1)
    ph = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    v = np.array([[np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)] for a in th for b in ph])
    f = []
    m = 2 * n
    for i in range(n):
        for j in range(m):
            a, b = i * m + j, i * m + (j + 1) % m
            c, d = a + m, b + m
            f += [[a, c, b], [b, c, d]]
    return v, np.array(f, dtype=np.int64)


def _cylinder(radius: float, half: float, n: int = 24) -> tuple[Array, np.ndarray]:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack((radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)))
    v = np.vstack((ring + [0, 0, -half], ring + [0, 0, half], [[0, 0, -half], [0, 0, half]]))
    f = []
    for j in range(n):
        k = (j + 1) % n
        f += [[j, k, n + j], [k, n + k, n + j], [2 * n, k, j], [2 * n + 1, n + j, n + k]]
    return v, np.array(f, dtype=np.int64)


def geom_mesh(model: mujoco.MjModel, g: int) -> tuple[Array, np.ndarray] | None:
    """Vertices (geom frame) and faces of geom g, or None for planes and unknown types."""
    t = int(model.geom_type[g])
    s = model.geom_size[g]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        v, f = _uv_sphere(8)
        return v * s[0], f
    if t == G.mjGEOM_CAPSULE:
        v, f = _uv_sphere(8)
        v = v * s[0]
        v[:, 2] += np.where(v[:, 2] >= 0, s[1], -s[1])
        return v, f
    if t == G.mjGEOM_CYLINDER:
        return _cylinder(s[0], s[1])
    if t == G.mjGEOM_BOX:
        c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * s
        f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        return c, f
    if t == G.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return np.array(model.mesh_vert[va : va + vn], dtype=float), np.array(model.mesh_face[fa : fa + fn])
    return None


def _rgb(rgba: Array) -> tuple[int, int, int]:
    return (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))


def depth_colour(height_m: float) -> tuple[int, int, int]:
    """Red at the tissue, yellow at half DROP_FAR_M, green from DROP_FAR_M up."""
    u = min(1.0, max(0.0, float(height_m) / DROP_FAR_M))
    return (255, int(255 * min(1.0, 2 * u)), 0) if u < 0.5 else (int(255 * (2 - 2 * u)), 255, 0)


def view_params(position: Array, look_at: Array, up: Array, fov_deg: float) -> str:
    """The viser page's URL parameters that start its camera at this pose."""
    def v(x: Array) -> str:
        return ",".join(f"{float(c):.5f}" for c in x)

    return (f"initialCameraPosition={v(position)}&initialCameraLookAt={v(look_at)}"
            f"&initialCameraUp={v(up)}&initialCameraFov={np.radians(fov_deg):.5f}")


#: the endoscope's vertical field of view (MuJoCo's camera default, as ``vfkit render``'s)
ENDOSCOPE_FOV_DEG = 45.0


def _quat_of_axis(axis: Array) -> Array:
    z = axis / np.linalg.norm(axis)
    x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return from_matrix(np.column_stack((x, np.cross(z, x), z)))


# ---------------------------------------------------------------------------------------
# the server
# ---------------------------------------------------------------------------------------
@dataclass
class LoopStats:
    """The control thread's timing: a step is late when it ends after its deadline (its
    release plus one period); a loop more than a period behind skips releases (counted)
    instead of running steps back to back."""

    steps: int = 0
    late_steps: int = 0
    skipped: int = 0
    wall_s: float = 0.0
    max_step_s: float = 0.0
    warm_up_s: float = 0.0
    late_overrun: int = 0
    late_wake: int = 0
    priority: str = ""

    @property
    def rate_hz(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else 0.0


@dataclass
class Readout:
    """What the page shows, in SI (the page shows mm and N)."""

    forces_n: tuple[Array, Array] = field(default_factory=lambda: (np.zeros(3), np.zeros(3)))
    shaft_distance_m: float = float("nan")
    guide_error_m: float = float("nan")
    status: str = "-"
    active: tuple[str, ...] = ()
    tips: tuple[Array, Array] = field(default_factory=lambda: (np.zeros(3), np.zeros(3)))
    anatomy_m: tuple[float, float] = (float("nan"), float("nan"))
    #: each tooltip's height above the tissue below it (m; nan: no tissue below)
    height_m: tuple[float, float] = (float("nan"), float("nan"))


class DemoServer:
    """The demo: a viser server, a 1 kHz control thread and a ~30 Hz scene thread."""

    def __init__(
        self, *, host: str = "127.0.0.1", port: int = 8080, preset: str = "A3",
        replay: str | Path | None = None, control_cpu: int | None = None,
        presets: dict[str, Preset] | None = None, workspace: Workspace | None = None,
        record_trials: bool = False, token: str | None = None, allow_remote: bool = False,
        writer: str = "first",
    ) -> None:
        """``presets``: the conditions the page offers (default ``CONDITIONS``; e.g. those of a
        ``--config`` file); ``workspace``: where the arms stand (default: the infant thorax,
        or, with ``replay``, the workspace the logged trial recorded); ``record_trials``:
        the control process records trials on request (``control_process.IN_TRIAL``) and
        sends them to ``trials_conn`` (``vfkit study --live``). ``token``: the run's secret
        in the page's address (default: a new one; ``vfkit.web``); ``allow_remote``: listen
        on a ``host`` beyond loopback; ``writer``: ``"first"`` (the first page connected
        controls the demo, the others view) or ``"none"`` (every page views: the study)."""
        check_bind(host, allow_remote=allow_remote)
        if writer not in ("first", "none"):
            raise ConfigError("writer", writer, '"first" or "none"')
        self.token = token or new_token()
        self.writer_policy = writer
        self.writer: Any = None
        #: the page's condition chooser changes nothing (``vfkit study --live`` sets it)
        self.condition_locked = False
        self.presets = dict(presets) if presets else {c: get_preset(c) for c in CONDITIONS}
        self.conditions = tuple(self.presets)
        if preset not in self.presets:
            raise ConfigError("preset", preset, f"one of {list(self.conditions)}")
        self.host = host
        self.requested_port = port
        self.replay: TrialLog | None = load_trial_log(replay) if replay is not None else None
        if workspace is None and self.replay is not None:
            workspace = self.replay.workspace
        self.ws = workspace or build_workspace()
        if [r.n for r in self.ws.robots] != [6, 6]:
            raise ConfigError(
                "workspace", [r.n for r in self.ws.robots],
                "two 6-joint arms (the demo's shared-memory layout)",
            )
        self.preset = self.presets[preset]
        if self.replay is not None:  # drawn with the preset the trial ran with, as recorded
            self.preset = self.replay.preset_used
            self.presets.setdefault(self.preset.name, self.preset)
            self.conditions = tuple(self.presets)
        self.camera = default_camera(self.ws.suture_site)
        self.scene: Scene = build_scene(self.ws, entry_radius_m=self.preset.d_safe_rcm_m)
        self.lock = threading.Lock()
        self._q0 = self.ws.q0.copy()
        self.readout = Readout()
        self._shm: Any = None
        self._table: Array | None = None
        self._proc: Any = None
        self._reset_count = 0
        self._labels: dict[str, tuple[str, ...]] = {}
        #: pin the control process to this CPU (None: let the OS choose)
        self.control_cpu = control_cpu
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        s = self._arm_states(self._q0)
        self.handle_home = [s[i].t + HANDLE_OFFSETS[i] for i in range(2)]
        self.handle_pos = [p.copy() for p in self.handle_home]
        self.handle_wxyz = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in range(2)]
        self.clutch = [False, False]
        self.server: viser.ViserServer | None = None
        self.record_trials = record_trials
        self.trials_conn: Any = None
        #: where ``_push_inputs`` sends the input table's slots instead of writing them
        #: (``vfkit study --live``: its input process, the table's one writer)
        self.push_inputs_to: Any = None

    # -- the control process -------------------------------------------------------------
    @property
    def q(self) -> Array:
        """The arms' joints now (rad): the control process's latest step."""
        if self._table is None:
            return self._q0.copy()
        return cp.read_seq(self._table, cp.OUT_SEQ, cp.OUT_Q, cp.OUT_Q + 12)

    @property
    def stats(self) -> LoopStats:
        if self._table is None:
            return LoopStats()
        o = cp.read_seq(self._table, cp.OUT_SEQ, cp.OUT_STEPS, cp.OUT_PRIORITY + 1).tolist()
        steps, late, skipped, wall, max_step, warm = o[:6]
        overrun, wake, prio = o[cp.OUT_LATE_OVERRUN - cp.OUT_STEPS :]
        return LoopStats(
            int(steps), int(late), int(skipped), wall, max_step, warm, int(overrun), int(wake),
            ("normal priority", "raised nice level", "SCHED_FIFO")[int(prio)],
        )

    def _push_inputs(self) -> None:
        """The handles, clutches, preset and reset count to the control process."""
        if self._table is None:
            return
        fields = {
            cp.IN_HPOS: np.concatenate(self.handle_pos), cp.IN_HWXYZ: np.concatenate(self.handle_wxyz),
            cp.IN_CLUTCH: np.array(self.clutch, dtype=float),
            cp.IN_PRESET: self.conditions.index(self.preset.name), cp.IN_RESET: self._reset_count,
        }
        if self.push_inputs_to is not None:
            self.push_inputs_to(fields)
        else:
            cp.write_seq(self._table, cp.IN_SEQ, fields)

    def _sync_from_table(self) -> None:
        """``handle_pos``, ``handle_wxyz`` and ``clutch`` as the input table has them (another
        writer, ``push_inputs_to``'s, moves the handles in ``vfkit study --live``)."""
        if self._table is None:
            return
        h = cp.read_seq(self._table, cp.IN_SEQ, cp.IN_HPOS, cp.IN_CLUTCH + 2)
        o = cp.IN_HWXYZ - cp.IN_HPOS
        self.handle_pos = [h[0:3].copy(), h[3:6].copy()]
        self.handle_wxyz = [h[o : o + 4].copy(), h[o + 4 : o + 8].copy()]
        self.clutch = [bool(h[cp.IN_CLUTCH - cp.IN_HPOS]), bool(h[cp.IN_CLUTCH - cp.IN_HPOS + 1])]

    def _handles_now(self) -> list[Array]:
        """The handles' positions the control loop was last given (the input table's; in
        ``vfkit study --live`` its input process writes them), else ``handle_pos``."""
        t = self._table
        if t is None:
            return self.handle_pos
        h = cp.read_seq(t, cp.IN_SEQ, cp.IN_HPOS, cp.IN_HPOS + 6)
        return [h[0:3], h[3:6]]

    def _pull(self) -> None:
        """The control process's forces, tooltips, status and active rows into ``readout``."""
        if self._table is None:
            return
        o = cp.read_seq(self._table, cp.OUT_SEQ, cp.OUT_FORCES, cp.OUT_ACTIVE + 1)
        f, tips = o[0:6], o[6:12]
        status = int(o[12])
        mask = int(o[13])
        labels = self._labels.get(self.preset.name)
        if labels is None:
            c = make_controller(self.preset, self.ws)
            labels = self._labels[self.preset.name] = c.joint_limits.labels + c.labels
        active = tuple(lab for i, lab in enumerate(labels) if mask >= 0 and mask >> i & 1)
        with self.lock:
            ro = self.readout
            ro.forces_n = (f[0:3].copy(), f[3:6].copy())
            ro.tips = (tips[0:3].copy(), tips[3:6].copy())
            ro.status = cp.STATUSES[status] if 0 <= status < len(cp.STATUSES) else "error"
            ro.active = active

    def _arm_states(self, q: Array) -> tuple[Any, Any]:
        n1 = self.ws.robots[0].n
        return self.ws.robots[0].state(q[:n1]), self.ws.robots[1].state(q[n1:])

    def _start_control(self) -> None:
        import multiprocessing as mp
        import os
        from multiprocessing import shared_memory

        self._shm = shared_memory.SharedMemory(create=True, size=8 * cp.SIZE)
        self._table = np.ndarray((cp.SIZE,), dtype=np.float64, buffer=self._shm.buf)
        self._table[:] = 0.0
        self._push_inputs()
        ctx = mp.get_context("spawn")
        send = None
        if self.record_trials:
            self.trials_conn, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=cp.control_main,
            args=(self._shm.name, tuple(self.presets.values()), self.control_cpu, self.ws, os.getpid(), send),
            name="vfkit-ctrl", daemon=True,
        )
        self._proc.start()
        deadline = time.time() + 300.0  # a first run on a machine compiles the kernel (~15 s)
        while self._table[cp.OUT_READY] == 0.0:
            if self._table[cp.OUT_ERROR] != 0.0 or not self._proc.is_alive() or time.time() > deadline:
                self.stop()
                raise RuntimeError("vfkit demo: the control process did not start (see its traceback above)")
            time.sleep(0.02)
        self._pull()

    # -- scene ---------------------------------------------------------------------------
    def _build_page(self, server: viser.ViserServer) -> None:
        m = self.scene.model
        self.scene.set_q(self.q)
        server.scene.set_up_direction("+z")
        self._light_scene(server)
        server.scene.add_grid(
            "/floor", width=1.5, height=1.5, cell_size=0.05, position=(0, 0, -0.4),
            cell_color=(70, 76, 88), section_color=(110, 118, 132), shadow_opacity=0.0,
        )
        self._body_nodes: dict[int, Any] = {}
        static: dict[tuple[int, int, int, float], list[tuple[Array, np.ndarray]]] = {}
        for b in range(m.nbody):
            for g in range(m.ngeom):
                if m.geom_bodyid[g] != b or m.geom_group[g] == GROUP_COLLISION_ONLY:
                    continue
                mesh = geom_mesh(m, g)
                if mesh is None:
                    continue
                v, f = mesh
                R = np.zeros(9)
                mujoco.mju_quat2Mat(R, m.geom_quat[g])
                v_body = v @ R.reshape(3, 3).T + m.geom_pos[g]
                rgba = m.geom_rgba[g]
                if b == 0:
                    key = (*_rgb(rgba), float(rgba[3]))
                    static.setdefault(key, []).append((v_body, f))
                else:
                    name = f"/robots/{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)}"
                    if b not in self._body_nodes:
                        self._body_nodes[b] = server.scene.add_frame(name, show_axes=False)
                    server.scene.add_mesh_simple(
                        f"{name}/g{g}", v_body, f, color=_rgb(rgba),
                        opacity=float(rgba[3]) if rgba[3] < 1 else None,
                    )
        for j, (key, parts) in enumerate(static.items()):
            vs, fs, off = [], [], 0
            for v, f in parts:
                vs.append(v)
                fs.append(f + off)
                off += len(v)
            server.scene.add_mesh_simple(
                f"/anatomy/part{j}", np.vstack(vs), np.vstack(fs), color=key[:3],
                opacity=key[3] if key[3] < 1 else None, side="double",
            )
        self._body_ids = np.array(list(self._body_nodes), dtype=np.int64)
        self._body_node_list = list(self._body_nodes.values())
        self._body_sent: tuple[Array, Array] | None = None  # the body poses last sent
        self._anat_tick = -1  # the anatomy clearance is computed every third scene tick
        self._fixture_nodes: dict[str, Any] = {}
        self._make_fixture_nodes(server)
        self._closest = server.scene.add_line_segments(
            "/fixtures/closest", np.zeros((1, 2, 3)), (255, 30, 30), thickness=4.0, thickness_units="screen"
        )
        self._arrows = server.scene.add_line_segments(
            "/forces", np.zeros((2, 2, 3)), (255, 120, 0), thickness=6.0, thickness_units="screen"
        )
        self._drops = server.scene.add_line_segments(
            "/depth/drop", np.zeros((2, 2, 3)), np.zeros((2, 2, 3), dtype=np.uint8), thickness=4.0,
            thickness_units="screen",
        )
        disc = _cylinder(2.5e-3, 1e-4, 24)
        self._feet = [server.scene.add_mesh_simple(f"/depth/foot{i}", disc[0], disc[1], color=(0, 255, 0),
                                                   opacity=0.85, side="double") for i in range(2)]
        self._handles = []
        for i in range(2):
            h = server.scene.add_transform_controls(
                f"/master{i + 1}", scale=0.03, position=self.handle_pos[i], disable_sliders=True
            )
            h.on_update(self._handle_callback(i))
            self._handles.append(h)
            server.scene.add_label(f"/master{i + 1}/label", f"master R{i + 1}", position=(0, 0, 0.012))
        self._update_scene_nodes()

    @staticmethod
    def _light_scene(server: viser.ViserServer) -> None:
        """A dark background and fixed lights (ambient + key + fill): under software WebGL
        (no GPU) viser's default environment lighting washed the scene out to faint grey on
        white; these keep the shafts, arms, thorax and fixtures apart at any renderer."""
        server.gui.configure_theme(dark_mode=True, show_share_button=False)
        # the panel docked at the right edge (viser's default floating panel covers the view
        # and ignores ``main_panel.minimize()``; the study page minimises the docked one)
        server.gui.main_panel.dock_right()
        bg = np.empty((2, 2, 3), dtype=np.uint8)
        bg[0], bg[1] = (34, 38, 48), (18, 20, 26)  # top lighter: a slight vertical gradient
        server.scene.set_background_image(bg, format="png")
        server.scene.configure_environment_map(None, environment_intensity=0.0)
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.add_light_ambient("/lights/ambient", color=(255, 255, 255), intensity=0.55)
        key = _quat_of_axis(np.array([0.3, 0.5, -1.0]))  # from above, behind the camera
        server.scene.add_light_directional("/lights/key", intensity=2.2, wxyz=tuple(key),
                                           position=(-0.3, -0.5, 1.0))
        server.scene.add_light_directional("/lights/fill", intensity=0.8, color=(200, 215, 255),
                                           wxyz=tuple(_quat_of_axis(np.array([-0.4, 0.6, 0.3]))),
                                           position=(0.4, -0.6, -0.3))

    def _make_fixture_nodes(self, server: viser.ViserServer) -> None:
        states = self._arm_states(self.q)
        ov = build_overlay(states, get_preset("A3"))
        for c in ov.cylinders:
            v, f = _cylinder(c.radius_m, c.half_length_m, 48)
            self._fixture_nodes[c.name] = server.scene.add_mesh_simple(
                f"/fixtures/{c.name}", v, f, color=_rgb(np.array(c.rgba)),
                # 1.6x the overlay's opacity: still see-through, yet clear on the dark background
                opacity=min(1.0, 1.6 * c.rgba[3]), side="double",
            )

    def _update_scene_nodes(self) -> None:
        self._pull()
        q = self.q if self.replay is None else self._replay_q()
        with self.lock:
            preset = self.preset
            readout = self.readout
        hpos = self._handles_now()
        key = (q.tobytes(), preset.name, tuple(p.tobytes() for p in hpos))
        if key == getattr(self, "_last_key", None):
            return  # nothing moved: send nothing, so the browser need not redraw
        self._last_key = key
        sc = self.scene
        sc.set_q(q)
        d = sc.data
        # only the bodies that moved since the last tick are sent (one array comparison here
        # instead of viser's two per node: the scene thread holds the GIL the input thread needs)
        ids = self._body_ids
        pos, quat = d.xpos[ids], d.xquat[ids]
        last = self._body_sent
        moved: list[int]
        if last is None:
            moved = list(range(len(ids)))
        else:
            moved = np.flatnonzero((pos != last[0]).any(axis=1) | (quat != last[1]).any(axis=1)).tolist()
        nodes = self._body_node_list
        for j in moved:
            nodes[j].position = pos[j]
            nodes[j].wxyz = quat[j]
        self._body_sent = (pos, quat)
        states = self._arm_states(q)
        ov = build_overlay(states, preset)
        shown = {c.name: c for c in ov.cylinders}
        for name, node in self._fixture_nodes.items():
            c = shown.get(name)
            if node.visible != (c is not None):
                node.visible = c is not None
            if c is not None:
                node.position = c.center
                node.wxyz = _quat_of_axis(c.axis)
        if ov.segments:
            self._closest.points = np.array([[ov.segments[0].a, ov.segments[0].b]])
            self._closest.visible = True
        else:
            self._closest.visible = False
        F = [self.camera.R @ f for f in readout.forces_n]
        self._arrows.points = np.array(
            [[hpos[i], hpos[i] + FORCE_ARROW_M_PER_N * F[i]] for i in range(2)]
        )
        # the anatomy clearance is a read-out only (shown at a third of the scene rate)
        self._anat_tick = (self._anat_tick + 1) % 3
        anat = sc.anatomy_distances(distmax_m=0.02) if self._anat_tick == 0 else None
        heights = self._update_drop_lines(states)
        with self.lock:
            self.readout.height_m = heights
            self.readout.shaft_distance_m = ov.shaft_distance_m
            self.readout.guide_error_m = ov.guide_error_m
            if anat is not None:
                self.readout.anatomy_m = (float(anat.distance_m[0]), float(anat.distance_m[1]))
            if self.replay is not None:
                self.readout.tips = (states[0].t.copy(), states[1].t.copy())

    def _update_drop_lines(self, states: Any) -> tuple[float, float]:
        """The depth cues (see DROP_FAR_M) for the scene's q; the heights (m, nan: none)."""
        m, d = self.scene.model, self.scene.data
        gid = np.zeros(1, dtype=np.int32)
        normal = np.zeros(3)
        down = np.array([0.0, 0.0, -1.0])
        pts = np.zeros((2, 2, 3))
        cols = np.zeros((2, 2, 3), dtype=np.uint8)
        heights = [float("nan"), float("nan")]
        for i in range(2):
            tip = np.asarray(states[i].t, dtype=float)
            h = mujoco.mj_ray(m, d, tip, down, DROP_GROUPS, 1, -1, gid, normal)
            foot = self._feet[i]
            if h < 0.0:  # nothing below (the tooltip outside the cavity)
                pts[i] = tip
                foot.visible = False
                continue
            heights[i] = h
            c = depth_colour(h)
            pts[i] = (tip, tip + h * down)
            cols[i] = c
            foot.position = tip + (h - 2e-4) * down
            foot.wxyz = _quat_of_axis(normal if normal @ normal > 0.5 else -down)
            foot.color = c
            foot.visible = True
        self._drops.points = pts.astype(np.float32)
        self._drops.colors = cols
        return heights[0], heights[1]

    def _replay_q(self) -> Array:
        assert self.replay is not None
        return self.replay.q_at(float(self._time_slider.value))

    def _handle_callback(self, i: int) -> Any:
        def cb(_: Any) -> None:
            h = self._handles[i]
            with self.lock:
                if self.push_inputs_to is not None:  # the other hand as its writer left it
                    self._sync_from_table()
                self.handle_pos[i] = np.asarray(h.position, dtype=float).copy()
                self.handle_wxyz[i] = np.asarray(h.wxyz, dtype=float).copy()
                self._push_inputs()

        return cb

    def _build_gui(self, server: viser.ViserServer) -> None:
        gui = server.gui
        #: the panel's title and folders (the study page hides them: the views are for the task)
        self.panel_items: list[Any] = [
            gui.add_markdown("**vfkit demo**: VFI + QP, two VS050 arms, infant thorax")
        ]
        if self.replay is None:
            self._cond = gui.add_dropdown("Condition", self.conditions, initial_value=self.preset.name)

            @self._cond.on_update
            def _(_: Any) -> None:
                with self.lock:
                    if self.condition_locked:  # the study sets the condition, never the page
                        if self._cond.value != self.preset.name:
                            self._cond.value = self.preset.name  # type: ignore[misc] # viser's stub
                        return
                    self.preset = self.presets[str(self._cond.value)]
                    self._push_inputs()

            reset = self._reset_button = gui.add_button("Reset")

            @reset.on_click
            def _(_: Any) -> None:
                if self.condition_locked:  # the study homes the handles itself
                    return
                with self.lock:
                    self._reset_count += 1
                    self.handle_pos = [p.copy() for p in self.handle_home]
                    self.handle_wxyz = [np.array([1.0, 0.0, 0.0, 0.0]) for _ in range(2)]
                    self._push_inputs()
                for h, p in zip(self._handles, self.handle_home):
                    h.position = p
                    h.wxyz = (1.0, 0.0, 0.0, 0.0)

            self._offsets = []
            for i in range(2):
                with gui.add_folder(f"Master R{i + 1}") as folder:
                    self.panel_items.append(folder)
                    clutch = gui.add_checkbox(f"R{i + 1} clutch", False)
                    clutch.on_update(self._clutch_callback(i, clutch))
                    off = gui.add_vector3(f"R{i + 1} offset (mm)", (0.0, 0.0, 0.0), step=1.0)
                    off.on_update(self._offset_callback(i, off))
                    self._offsets.append(off)
        else:
            T = float(self.replay.t[-1])
            self._time_slider: Any = gui.add_slider("time (s)", 0.0, T, step=0.01, initial_value=0.0)
            self._play = gui.add_checkbox("play", True)
        with gui.add_folder("Read-outs") as folder:
            self.panel_items.append(folder)
            self._ro: dict[str, Any] = {
                k: gui.add_text(k, "-", disabled=True)
                for k in ("F1 (N)", "F2 (N)", "shaft-shaft (mm)", "tip-guide error (mm)",
                          "QP status", "active", "anatomy clearance (mm)", "tip height (mm)", "loop")
            }

    def _clutch_callback(self, i: int, h: Any) -> Any:
        def cb(_: Any) -> None:
            with self.lock:
                self.clutch[i] = bool(h.value)
                self._push_inputs()

        return cb

    def _offset_callback(self, i: int, h: Any) -> Any:
        def cb(_: Any) -> None:
            p = self.handle_home[i] + 1e-3 * np.asarray(h.value, dtype=float)
            with self.lock:
                self.handle_pos[i] = p
                self._push_inputs()
            self._handles[i].position = p

        return cb

    def _update_readouts(self) -> None:
        st = self.stats
        with self.lock:
            r = self.readout
            f1, f2 = (float(np.linalg.norm(f)) for f in r.forces_n)
            vals = {
                "F1 (N)": f"{f1:.3f}",
                "F2 (N)": f"{f2:.3f}",
                "shaft-shaft (mm)": f"{1e3 * r.shaft_distance_m:.2f}",
                "tip-guide error (mm)": f"{1e3 * r.guide_error_m:.2f}",
                "QP status": r.status if self.replay is None else "replay",
                "active": ", ".join(r.active) or "none",
                "anatomy clearance (mm)": f"{1e3 * r.anatomy_m[0]:.1f} / {1e3 * r.anatomy_m[1]:.1f}",
                "tip height (mm)": f"{1e3 * r.height_m[0]:.1f} / {1e3 * r.height_m[1]:.1f}",
                "loop": f"{st.rate_hz:.0f} Hz, late {st.late_steps} of {st.steps}",
            }
        for k, v in vals.items():
            if self._ro[k].value != v:
                self._ro[k].value = v

    def _scene_loop(self) -> None:
        period = 1.0 / SCENE_HZ
        last = time.perf_counter()
        k = 0
        while not self._stop.is_set():
            t0 = time.perf_counter()
            if self.replay is not None and self._play.value:
                T = float(self.replay.t[-1])
                self._time_slider.value = float((self._time_slider.value + (t0 - last)) % max(T, 1e-9))
            last = t0
            assert self.server is not None  # the loop is started by start(), after the server
            # one tick's node updates grouped: each view applies them in the same frame
            with self.server.atomic():
                self._update_scene_nodes()
            if k % 3 == 0:
                self._update_readouts()
            k += 1
            self._stop.wait(max(0.0, period - (time.perf_counter() - t0)))

    def endoscope_view_params(self) -> str:
        """URL parameters for a viser page that looks through the endoscope (the camera the
        masters' motion is mapped in: image right and up are the masters' x and y)."""
        cam = self.camera
        return view_params(cam.position, self.ws.suture_site, cam.R[:, 1], ENDOSCOPE_FOV_DEG)

    def overview_view_params(self) -> str:
        o = OVERVIEW_CAMERA
        return view_params(np.array(o["position"]), np.array(o["look_at"]), np.array(o["up"]), 50.0)

    # -- lifecycle -----------------------------------------------------------------------
    @property
    def view_path(self) -> str:
        """The path of the page (with the run's token: ``vfkit.web``), ending in ``/``."""
        return f"{TOKEN_PATH}{self.token}/"

    @property
    def url(self) -> str:
        """The address a person opens (the token in its path)."""
        return f"http://{display_address(self.host)}:{self.port}{self.view_path}"

    def start(self) -> None:
        guard = Guard.for_host(self.host, token=self.token)
        server = start_viser(guard, host=self.host, port=self.requested_port, verbose=False)
        self.server = server
        self.port = server.get_port()
        self.writer = ViserWriter(server, policy=self.writer_policy)
        self._build_gui(server)
        self._build_page(server)

        # the overview for a page that does not say otherwise: a page's URL parameters
        # (initialCameraPosition, ...; see endoscope_view_params) take priority over these
        ic = server.initial_camera
        ic.position = OVERVIEW_CAMERA["position"]
        ic.look_at = OVERVIEW_CAMERA["look_at"]
        ic.up = OVERVIEW_CAMERA["up"]
        if self.replay is None:
            self._start_control()
        self._threads.append(threading.Thread(target=self._scene_loop, name="vfkit-scene", daemon=True))
        for t in self._threads:
            t.start()

    def wait(self) -> None:
        while not self._stop.is_set():
            self._stop.wait(0.5)

    def stop(self) -> None:
        self._stop.set()
        if self._table is not None:
            self._table[cp.IN_STOP] = 1.0
        if self._proc is not None:
            # a running loop sees IN_STOP within a period; one still starting up (compiling,
            # warming up) does not look at it yet: SIGTERM stops it at once
            running = self._table is not None and self._table[cp.OUT_READY] != 0.0
            end_process(self._proc, grace_s=5.0 if running else 0.0)
            self._proc = None
        if self._shm is not None:
            self._table = None
            self._shm.close()
            self._shm.unlink()
            self._shm = None
        for t in self._threads:
            if t.ident is not None:  # started
                t.join(timeout=2.0)
        server, self.server = self.server, None
        if server is not None:
            server.stop()
