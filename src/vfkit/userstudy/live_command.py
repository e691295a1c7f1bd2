"""``vfkit study --live``: start the study's servers, print the study page's address (with
the run's token) first, and on Ctrl-C or SIGTERM stop and say what was kept (exit status
130 or 143, as docs/index.md says)."""

from __future__ import annotations

import argparse
import sys

from vfkit import procs
from vfkit.errors import ConfigError
from vfkit.userstudy.live import StudyServer
from vfkit.userstudy.protocol import load_protocol, participant_number
from vfkit.web import remote_warning


def run_live(args: argparse.Namespace) -> int:
    """The command (``vfkit.experiments.commands`` parses its flags)."""
    if not args.participant:
        raise ConfigError("--participant", None, "a participant ID with --live (P07)")
    participant_number(args.participant)
    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", args.port, "a TCP port from 0 to 65535")
    server = StudyServer(args.out, args.participant, load_protocol(args.protocol), host=args.host,
                         port=args.port, allow_remote=bool(getattr(args, "allow_remote", False)))
    warn = remote_warning(args.host, "vfkit study --live")
    if warn:
        print(warn, file=sys.stderr, flush=True)
    try:
        server.start()
        s = server.session
        print(f"vfkit study --live: open the study page at {server.url}", flush=True)
        print(f"vfkit study --live: participant {s.participant} (order {'-'.join(s.state['order'])}), "
              f"step {s.position + 1} of {len(s.state['steps'])} (the address holds this run's token: "
              "give it to no one else; one tab controls, another views; Ctrl-C to stop, then the same "
              "command resumes)", flush=True)
        prio = server.input.priority if server.input is not None else ""
        if not prio.startswith("SCHED_FIFO"):
            print(f"vfkit study --live: the input process runs at {prio}, not SCHED_FIFO: on a busy "
                  "machine (the 3D views drawn in software) a device sample can wait for the CPU; "
                  "allow real-time priority (e.g. an rtprio limit, docs/user-study.md)",
                  file=sys.stderr, flush=True)
        server.wait()
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (procs.Terminated)
        server.stop()
        print(f"vfkit study --live: {procs.stop_reason(exc)}: {kept(server)}", file=sys.stderr, flush=True)
        return procs.EXIT_TERMINATED if isinstance(exc, procs.Terminated) else 130
    finally:
        server.stop()
    return 0


def kept(server: object) -> str:
    """What a stopped live study kept: the steps done, the trial that ran (not kept), where."""
    s = getattr(server, "session", None)
    if s is None:
        return "nothing was started"
    n = len(s.state["steps"])
    done = s.position
    step = s.state["steps"][done] if done < n else None
    left = "" if step is None else (f"; step {done + 1} ({step['kind']}) was not done and comes first "
                                    "when resumed")
    return (f"kept {done} of {n} steps of participant {s.participant} in {s.folder}{left}; "
            "run the same command again to resume")
