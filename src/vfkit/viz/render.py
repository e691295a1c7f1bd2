"""Offscreen MuJoCo rendering of a logged trial: endoscope view | overview, fixtures drawn.

Headless: MUJOCO_GL=egl (software EGL works without a GPU); osmesa as the fallback.
The fixtures of each frame (LVF cylinder and planes, guide cylinder, shaft-shaft closest
points) are added to the MuJoCo scene as extra geoms (``mjv_initGeom``); the entry spheres
are part of the model.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vfkit.errors import ConfigError
from vfkit.presets import Preset
from vfkit.quat import Array
from vfkit.viz.overlay import Overlay, build_overlay
from vfkit.viz.trial_log import TrialLog

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)

from vfkit.mjscene import Scene, build_scene  # noqa: E402
from vfkit.teleop.master import default_camera
from vfkit.workspace import Workspace, build_workspace  # noqa: E402

VIDEO_SUFFIXES = (".mp4", ".gif")


def _frame_of_axis(axis: Array) -> Array:
    z = axis / np.linalg.norm(axis)
    x = np.cross(z, [1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(z, x), z))


def add_overlay(scn: mujoco.MjvScene, overlay: Overlay) -> None:
    """Append the overlay's cylinders and segments to a MuJoCo scene (as visual geoms)."""
    for c in overlay.cylinders:
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([c.radius_m, c.half_length_m, 0.0]),
            np.asarray(c.center, dtype=float), _frame_of_axis(np.asarray(c.axis)).ravel(),
            np.array(c.rgba, dtype=np.float32),
        )
        scn.ngeom += 1
    for s in overlay.segments:
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
            np.array(s.rgba, dtype=np.float32),
        )
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 3e-4, np.asarray(s.a), np.asarray(s.b))
        scn.ngeom += 1


class TrialRenderer:
    """Renders side-by-side frames (endoscope | overview) of configurations q."""

    def __init__(
        self, *, ws: Workspace | None = None, preset: Preset, width: int = 480, height: int = 360,
        scene: Scene | None = None,
    ) -> None:
        self.ws = ws or build_workspace()
        cam = default_camera(self.ws.suture_site)
        self.scene = scene or build_scene(
            self.ws, entry_radius_m=preset.d_safe_rcm_m, cameras={"endoscope": (cam.position, cam.R)}
        )
        self.preset = preset
        m = self.scene.model
        if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            limit = f"at most {m.vis.global_.offwidth} x {m.vis.global_.offheight} pixels"
            raise ConfigError("size", (width, height), limit)
        self.renderer = mujoco.Renderer(m, height, width, max_geom=4000)
        self.option = mujoco.MjvOption()
        for grp in range(6):
            self.option.geomgroup[grp] = 1
        self.option.geomgroup[3] = 0  # collision-only patches of a user mesh
        # the endoscope looks from inside the cavity: the wall and ribs would hide the site
        self.endo_option = mujoco.MjvOption()
        for grp in range(6):
            self.endo_option.geomgroup[grp] = 1
        self.endo_option.geomgroup[1] = 0
        self.endo_option.geomgroup[3] = 0

    def frame(self, q: Array) -> np.ndarray:
        sc = self.scene
        sc.set_q(q)
        n1 = self.ws.robots[0].n
        states = (self.ws.robots[0].state(q[:n1]), self.ws.robots[1].state(q[n1:]))
        overlay = build_overlay(states, self.preset)
        halves = []
        for cam, opt in (("endoscope", self.endo_option), ("overview", self.option)):
            self.renderer.update_scene(sc.data, camera=cam, scene_option=opt)
            add_overlay(self.renderer.scene, overlay)
            halves.append(self.renderer.render().copy())
        return np.concatenate(halves, axis=1)

    def close(self) -> None:
        self.renderer.close()


def frame_times(log: TrialLog, fps: float) -> Array:
    return np.arange(log.t[0], log.t[-1] + 1e-12, 1.0 / fps)


def render_frames(log: TrialLog, *, fps: float = 30.0, width: int = 512, height: int = 384,
                  progress: bool = True, max_frames: int | None = None) -> Iterator[np.ndarray]:
    from tqdm import tqdm

    times = frame_times(log, fps)
    if max_frames is not None:
        times = times[:max_frames]
    r = TrialRenderer(preset=log.preset_used, width=width, height=height, ws=log.workspace)
    try:
        for ts in tqdm(times, desc="render", unit="frame", disable=not progress):
            yield r.frame(log.q_at(float(ts)))
    finally:
        r.close()


def render_trial(log: TrialLog, out: str | Path, *, fps: float = 30.0, width: int = 512,
                 height: int = 384, progress: bool = True, max_frames: int | None = None) -> dict[str, float]:
    """Write the video (.mp4 or .gif; endoscope | overview side by side, so 2 ``width`` x
    ``height`` pixels); returns {'frames', 'seconds', 'fps_rendered'}. ``width`` and
    ``height`` must be multiples of 16 (the H.264 macroblock: other sizes get rescaled). An
    .mp4 is streamed to the encoder frame by frame (memory does not grow with the trial's
    length); the file appears, atomically, once it is whole."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ConfigError("--out", str(out), f"a file ending in one of {VIDEO_SUFFIXES}")
    if not (np.isfinite(fps) and 1 <= fps <= 120):
        raise ConfigError("--fps", fps, "a frame rate from 1 to 120")
    for name, v in (("--width", width), ("--height", height)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 16 or v % 16:
            near = max(16, int(round(float(v) / 16.0)) * 16) if isinstance(v, (int, float)) else 16
            raise ConfigError(name, v, f"a multiple of 16 pixels (H.264 macroblocks), e.g. {near}")
    if max_frames is not None and (isinstance(max_frames, bool) or int(max_frames) < 1):
        raise ConfigError("--max-frames", max_frames, "an integer >= 1 (default: all frames)")
    if suffix == ".mp4":
        _check_mp4_writer()
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    frames = render_frames(log, fps=fps, width=width, height=height, progress=progress, max_frames=max_frames)
    tmp = out.with_name(f".{out.name}.part{out.suffix}")
    try:
        count = _write_gif(tmp, frames, fps) if suffix == ".gif" else _write_mp4(tmp, frames, fps)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    elapsed = time.perf_counter() - t0
    rate = count / max(elapsed, 1e-9)
    return {"frames": float(count), "seconds": elapsed, "fps_rendered": rate}


def _write_mp4(out: Path, frames: Iterator[np.ndarray], fps: float) -> int:
    """Stream the frames to ffmpeg (H.264) one at a time: memory stays one frame's."""
    import imageio.v2 as iio2

    count = 0
    with iio2.get_writer(out, format="FFMPEG", mode="I", fps=fps, codec="libx264", macro_block_size=16) as w:
        for fr in frames:
            w.append_data(fr)  # type: ignore[attr-defined]
            count += 1
    return count


def _write_gif(out: Path, frames: Iterator[np.ndarray], fps: float) -> int:
    """A looping GIF: each frame is reduced to its 256-colour palette as it is rendered (one
    byte a pixel, a third of the RGB frame; a GIF encoder needs all frames before it writes)."""
    from PIL import Image

    pal = [Image.fromarray(fr).quantize(colors=256, method=Image.Quantize.MEDIANCUT) for fr in frames]
    pal[0].save(out, format="GIF", save_all=True, append_images=pal[1:], duration=1000.0 / fps, loop=0)
    return len(pal)


def _check_mp4_writer() -> None:
    try:
        import imageio_ffmpeg  # noqa: F401
        return
    except ImportError:
        pass
    try:
        import av  # noqa: F401
        return
    except ImportError:
        raise ConfigError(
            "--out", ".mp4", "a .gif file here: writing mp4 needs the imageio-ffmpeg (or av) package"
        ) from None
