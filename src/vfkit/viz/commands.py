"""`vfkit render` and `vfkit demo`."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

from vfkit.cliutil import add_config_workspace, add_out, positive_int
from vfkit.errors import ConfigError


def _render(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.outdir import prepare_out_file
    from vfkit.viz.render import render_trial
    from vfkit.viz.trial_log import load_trial_log

    if Path(args.out).suffix.lower() not in (".mp4", ".gif"):
        raise ConfigError("--out", args.out, "a video file name ending in .mp4 or .gif")
    prepare_out_file(args.out, option="--out", force=args.force)
    log = load_trial_log(args.trial_log)
    if args.workspace:
        from vfkit.workspace import load_workspace

        if log.workspace is not None:
            print("vfkit render: the log recorded its workspace; --workspace replaces it", file=sys.stderr)
        log = dataclasses.replace(log, workspace=load_workspace(args.workspace))
    info = render_trial(
        log, Path(args.out), fps=args.fps, width=args.width, height=args.height,
        progress=not args.quiet, max_frames=args.max_frames,
    )
    print(f"wrote {args.out}: {int(info['frames'])} frames in {info['seconds']:.2f} s "
          f"({info['fps_rendered']:.1f} frames/s)")
    return 0


def host_warning(host: str, what: str = "vfkit demo") -> str | None:
    """The warning printed when the demo listens beyond this machine (None on loopback)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.web import remote_warning

    return remote_warning(host, what)


def _config_tables(path: str) -> set[str]:
    """The preset tables a --config file defines (read after load_presets checked it)."""
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.fileio import read_toml
    from vfkit.presets import NON_PRESET_TABLES

    return {k for k in read_toml(path) if k not in NON_PRESET_TABLES}


def _demo(args: argparse.Namespace) -> int:
    # imported here, not at the top: `vfkit --help` and other commands start fast
    from vfkit.viz.demo import CONDITIONS, DemoServer

    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", args.port, "a TCP port from 0 to 65535")
    if args.control_cpu is not None and args.control_cpu not in os.sched_getaffinity(0):
        cpus = sorted(os.sched_getaffinity(0))
        raise ConfigError("--control-cpu", args.control_cpu, f"one of the CPUs {cpus}")
    from vfkit.cliutil import workspace_from_args

    presets = None
    if args.config:
        from vfkit.presets import load_presets

        allp = load_presets(args.config)
        defined = _config_tables(args.config)
        presets = {k: v for k, v in allp.items() if k in CONDITIONS or k in defined}
    server = DemoServer(
        host=args.host, port=args.port, preset=args.preset, replay=args.replay, control_cpu=args.control_cpu,
        presets=presets, workspace=workspace_from_args(args), allow_remote=args.allow_remote,
    )
    warn = host_warning(args.host)
    if warn:
        print(warn, file=sys.stderr, flush=True)
    try:  # Ctrl-C or SIGTERM (vfkit.procs.Terminated, a KeyboardInterrupt), even while starting
        server.start()
        print(f"vfkit demo: open {server.url} (Ctrl-C to stop; the address holds this run's token, "
              "the first tab controls, others view)", flush=True)
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    return 0


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("render", help="render a logged trial (endoscope | overview) to .mp4 or .gif")
    p.add_argument("trial_log", help="trial log .npz (t, q[, preset]) or a vfkit.sim log")
    add_out(p, "output video, .mp4 or .gif; an existing file only with --force", metavar="FILE")
    p.add_argument(
        "--force", action="store_true",
        help="replace --out if it exists (default off: an existing file is refused)",
    )
    p.add_argument(
        "--fps", type=float, default=30.0, help="frames per second of the video [1/s] (default 30)"
    )
    p.add_argument(
        "--width", type=int, default=512, help="width of each half [pixels, a multiple of 16] (default 512)"
    )
    p.add_argument("--height", type=int, default=384, help="height [pixels, a multiple of 16] (default 384)")
    p.add_argument(
        "--max-frames", type=positive_int, default=None, metavar="N",
        help="render only the first N frames (default: all)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar (default off)")
    p.add_argument(
        "--workspace", default=None, metavar="FILE",
        help="a TOML file with a [workspace] table, for a log that recorded none (default: the workspace "
        "the log recorded, else the infant-thorax set-up)",
    )
    p.set_defaults(func=_render)

    d = sub.add_parser("demo", help="interactive browser demo (viser): drag the masters")
    d.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, loopback only)")
    d.add_argument("--allow-remote", action="store_true",
                   help="allow a --host beyond loopback (default off; docs/security.md)")
    d.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 = any free port)")
    d.add_argument(
        "--preset", default="A3",
        help="the condition at start: A1, A2, A3, A3_ANATOMY (A3 with the thorax mesh kept out) or a "
        "preset --config defines (default A3); the page offers these and the presets of --config",
    )
    add_config_workspace(d)
    d.add_argument(
        "--replay", default=None,
        help="play a logged trial with a time slider, in the workspace it recorded (default: live)",
    )
    d.add_argument(
        "--control-cpu", type=int, default=None,
        help="pin the 1 kHz control process to this CPU (default: not pinned)",
    )
    d.set_defaults(func=_demo)
