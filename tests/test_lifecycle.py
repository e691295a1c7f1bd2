"""Every process vfkit starts ends when its parent ends, however the parent ends:
`vfkit demo` (its 1 kHz control process), `vfkit study --live` (its control
process and its input process) and `vfkit study --jobs 2` (its pool workers), stopped with
SIGTERM (handled: stopped as Ctrl-C stops them) and with SIGKILL (not handled: the children
see their parent die, ``vfkit.procs``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")

#: how long the children may take to end once their parent is gone (s)
GONE_WITHIN_S = 5.0


def _vfkit(*args: str) -> list[str]:
    return [sys.executable, "-m", "vfkit.cli", *args]


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(ppid, state, start time) of a process, None when there is none."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = raw[raw.rindex(")") + 2 :].split()  # after "pid (comm) "
    return int(fields[1]), fields[0], int(fields[19])


def descendants(pid: int) -> dict[int, int]:
    """Every live descendant of ``pid``: {pid: start time} (a pid reused later is not it)."""
    ppid: dict[int, int] = {}
    start: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            s = _stat(int(d.name))
            if s is not None and s[1] != "Z":
                ppid[int(d.name)], start[int(d.name)] = s[0], s[2]
    out: dict[int, int] = {}
    todo = [pid]
    while todo:
        p = todo.pop()
        for c, pp in ppid.items():
            if pp == p and c not in out:
                out[c] = start[c]
                todo.append(c)
    return out


def alive(procs: dict[int, int]) -> dict[int, str]:
    """Those of ``procs`` still running (a zombie has ended: it waits only to be reaped)."""
    out = {}
    for pid, started in procs.items():
        s = _stat(pid)
        if s is not None and s[2] == started and s[1] != "Z":
            out[pid] = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
    return out


def _wait_gone(children: dict[int, int], timeout_s: float = GONE_WITHIN_S) -> dict[int, str]:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        left = alive(children)
        if not left:
            return left
        time.sleep(0.05)
    return alive(children)


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    """``vfkit ARGS`` with its output in cwd/stdout.txt and cwd/stderr.txt."""
    return subprocess.Popen(
        _vfkit(*args), cwd=cwd, stdout=(cwd / "stdout.txt").open("w"), stderr=(cwd / "stderr.txt").open("w"),
        text=True, start_new_session=True,  # its own process group, as a service's would be
    )


def _stderr(proc: subprocess.Popen, cwd: Path, timeout_s: float = 20.0) -> str:
    proc.wait(timeout=timeout_s)
    return (cwd / "stderr.txt").read_text()


def _cleanup(proc: subprocess.Popen, children: dict[int, int]) -> None:
    """Whatever the test found, no process of it outlives the test."""
    for pid in alive(children):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


def _wait_line(proc: subprocess.Popen, cwd: Path, text: str, timeout_s: float = 90.0) -> None:
    """Until the process's stdout has ``text`` (the demo prints its address once the
    control process runs)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if text in (cwd / "stdout.txt").read_text():
            return
        assert proc.poll() is None, (cwd / "stderr.txt").read_text()
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} on stdout within {timeout_s} s")


def _demo_running(tmp_path: Path) -> tuple[subprocess.Popen, dict[int, int]]:
    proc = _start(["demo", "--port", "0"], tmp_path)  # any free port; it opens no browser
    try:
        _wait_line(proc, tmp_path, "vfkit demo: open http://")
        children = descendants(proc.pid)
        ctrl = [p for p in children if "spawn_main" in alive({p: children[p]}).get(p, "")]
        assert ctrl, f"no control process among {alive(children)}"
    except BaseException:
        _cleanup(proc, descendants(proc.pid))
        raise
    return proc, children


def _live_study_running(tmp_path: Path) -> tuple[subprocess.Popen, dict[int, int]]:
    """``vfkit study --live`` serving its page: the control process and the input process
    (``vfkit.userstudy.input_process``) running."""
    proc = _start(["study", "--live", "--participant", "P01", "--out", str(tmp_path / "people"), "--port", "0"],
                  tmp_path)
    try:
        _wait_line(proc, tmp_path, "vfkit study --live: participant")
        children = descendants(proc.pid)
        spawned = [p for p in children if "spawn_main" in alive({p: children[p]}).get(p, "")]
        assert len(spawned) >= 2, f"no control and input processes among {alive(children)}"
    except BaseException:
        _cleanup(proc, descendants(proc.pid))
        raise
    return proc, children


def _study_running(tmp_path: Path) -> tuple[subprocess.Popen, dict[int, int]]:
    out = tmp_path / "study"
    proc = _start(
        ["study", "--operators", "1", "--trials", "6", "--jobs", "2", "--seed", "3", "--out", str(out)], tmp_path
    )
    deadline = time.time() + 90.0
    children: dict[int, int] = {}
    while time.time() < deadline and len(children) < 2:  # the two pool workers
        assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
        time.sleep(0.05)
        children = descendants(proc.pid)
    if len(children) < 2:
        _cleanup(proc, children)
        raise AssertionError(f"two pool workers were not started: {alive(children)}")
    time.sleep(1.0)  # the workers are inside their trials (18 of them: a few seconds on a quiet machine)
    return proc, children


#: the programs with child processes: how to start one, and its name in messages
_APPS = {"demo": (_demo_running, "the demo"), "live study": (_live_study_running, "vfkit study --live")}


@pytest.mark.parametrize(
    "app", ["demo", pytest.param("live study", marks=pytest.mark.slow)]  # ~10 s: servers, warm-up
)
def test_sigterm_stops_the_child_processes(app, tmp_path):
    """The demo's control process; the live study's control and input processes."""
    start, name = _APPS[app]
    proc, children = start(tmp_path)
    try:
        proc.send_signal(signal.SIGTERM)
        err = _stderr(proc, tmp_path)
        # the demo stops as Ctrl-C stops it; the live study says what it kept, status 143
        assert proc.returncode == (0 if app == "demo" else 143), err
        assert "Traceback" not in err, err
        if app == "live study":
            assert "terminated (SIGTERM): kept 0 of" in err and "run the same command again" in err, err
        left = _wait_gone(children)
        assert not left, f"still running after {name} ended: {left}"
    finally:
        _cleanup(proc, children)


@pytest.mark.parametrize("app", ["demo", "live study"])
def test_sigkill_leaves_no_child_process(app, tmp_path):
    start, name = _APPS[app]
    proc, children = start(tmp_path)
    try:
        proc.kill()
        proc.wait(timeout=10)
        left = _wait_gone(children)
        assert not left, f"still running after {name} was killed: {left}"
    finally:
        _cleanup(proc, children)


def test_study_sigterm_stops_workers_and_says_what_was_kept(tmp_path):
    proc, children = _study_running(tmp_path)
    try:
        proc.send_signal(signal.SIGTERM)
        err = _stderr(proc, tmp_path)
        assert proc.returncode == 128 + signal.SIGTERM, err
        lines = [ln for ln in err.splitlines() if ln.startswith("vfkit:")]
        assert len(lines) == 1 and lines[0].startswith("vfkit: terminated (SIGTERM): kept"), err
        assert "--resume" in lines[0] and "Traceback" not in err, err
        assert not list(tmp_path.rglob("*.tmp"))  # no half-written file
        left = _wait_gone(children)
        assert not left, f"pool workers still running after the study ended: {left}"
    finally:
        _cleanup(proc, children)


def test_study_sigkill_leaves_no_pool_worker(tmp_path):
    proc, children = _study_running(tmp_path)
    try:
        proc.kill()
        proc.wait(timeout=10)
        left = _wait_gone(children)
        assert not left, f"pool workers still running after the study was killed: {left}"
    finally:
        _cleanup(proc, children)


# ---------------------------------------------------------------------------------------
# vfkit.procs itself: the watcher alone (as on macOS) and the parent that died first
# ---------------------------------------------------------------------------------------
_MIDDLE = textwrap.dedent(
    """
    import os, subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(os.getpid())])
    print(child.pid, flush=True)
    time.sleep(60)
    """
)


def _orphan_test(child_code: str) -> None:
    """A middle process starts a child running ``child_code`` (given the middle's pid),
    then is SIGKILLed: the child must end."""
    mid = subprocess.Popen(
        [sys.executable, "-c", _MIDDLE, child_code], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    children: dict[int, int] = {}
    try:
        assert mid.stdout is not None
        pid = int(mid.stdout.readline())
        s = _stat(pid)
        assert s is not None
        children = {pid: s[2]}
        time.sleep(1.0)  # the child has bound itself
        assert alive(children)
        mid.kill()
        mid.wait(timeout=10)
        left = _wait_gone(children)
        assert not left, left
    finally:
        _cleanup(mid, children)
        if mid.stdout is not None:
            mid.stdout.close()


def test_watcher_alone_ends_an_orphan():
    """Without the parent-death signal (macOS): the watcher thread sees the parent gone."""
    _orphan_test(textwrap.dedent(
        """
        import sys, time
        from vfkit import procs
        procs.watch_parent(int(sys.argv[1]))
        while True:
            time.sleep(0.01)
        """
    ))


def test_parent_death_signal_alone_ends_an_orphan():
    if not sys.platform.startswith("linux"):
        pytest.skip("prctl(PR_SET_PDEATHSIG) is Linux's")
    _orphan_test(textwrap.dedent(
        """
        import time
        from vfkit import procs
        assert procs.set_parent_death_signal()
        while True:
            time.sleep(0.01)
        """
    ))


def test_a_child_whose_parent_died_before_it_bound_itself_ends():
    """``bind_to_parent`` with a pid that is not (any more) the parent: it ends at once."""
    r = subprocess.run(
        [sys.executable, "-c", "from vfkit import procs; procs.bind_to_parent(1 << 30); print('ran on')"],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 128 + signal.SIGTERM and "ran on" not in r.stdout


def test_sigterm_raises_terminated_and_restores_the_handler():
    from vfkit import procs

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as exc, procs.sigterm_raises():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    assert isinstance(exc.value, procs.Terminated)
    assert procs.stop_reason(exc.value) == procs.TERMINATED
    assert procs.stop_reason(KeyboardInterrupt()) == "interrupted"
    assert signal.getsignal(signal.SIGTERM) == before


_FINALIZER_SCRIPT = r"""
import os, signal, sys, time
from vfkit import procs
mode = sys.argv[1]

class Slow:
    def __del__(self):
        # the signal comes while this finalizer runs: its handler raises here, where
        # Python would print "Exception ignored" and drop the exception
        os.kill(os.getpid(), signal.SIGTERM if mode != "int" else signal.SIGINT)
        for _ in range(1000):
            pass

if mode == "study":
    from vfkit.experiments import study
    signal.signal(signal.SIGTERM, study._on_sigterm)
    study._IN_TASK = True
    expected = study._Terminated
elif mode == "control":
    from vfkit.viz import control_process
    signal.signal(signal.SIGTERM, control_process._on_sigterm)
    expected = SystemExit
ctx = procs.sigterm_raises() if mode in ("cli", "int") else None
if ctx is not None:
    ctx.__enter__()
    expected = procs.Terminated if mode == "cli" else KeyboardInterrupt
try:
    Slow()  # freed at once: its __del__ runs here
    for _ in range(5000):
        time.sleep(0.001)
    print("not stopped")
except expected as exc:
    print("stopped", type(exc).__name__)
"""


@pytest.mark.parametrize("mode", ["study", "control", "cli", "int"])
def test_a_signal_that_lands_in_a_finalizer_is_not_lost(mode):
    """CI once saw a pool worker's SIGTERM raise inside llvmlite's ``__del__``: Python
    printed the traceback, dropped the exception and the worker carried on. Each of vfkit's
    raising handlers now gets the signal delivered again (``procs.raise_from_signal``)."""
    r = subprocess.run(
        [sys.executable, "-c", _FINALIZER_SCRIPT, mode], capture_output=True, text=True, timeout=60,
    )
    assert r.stdout.startswith("stopped"), (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "ignored" not in r.stderr, r.stderr


def test_in_process_a_swallowed_sigterm_comes_again(monkeypatch):
    """The same in this process, where pytest has put its own ``sys.unraisablehook`` in:
    vfkit's goes in front of it when the handler runs, and passes other exceptions on."""
    from vfkit import procs

    class Slow:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):
                pass

    with pytest.raises(procs.Terminated), procs.sigterm_raises():
        Slow()
        for _ in range(5000):
            time.sleep(0.001)
    seen: list = []
    monkeypatch.setattr(procs, "_previous_hook", seen.append)  # what was there before
    monkeypatch.setattr(sys, "unraisablehook", procs._swallowed_signal_hook)  # noqa: SLF001
    sys.unraisablehook(types.SimpleNamespace(exc_value=ValueError("other")))
    monkeypatch.undo()
    assert len(seen) == 1 and isinstance(seen[0].exc_value, ValueError)
