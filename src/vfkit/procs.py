"""Processes vfkit starts end when their parent ends, however the parent ends.

Every process vfkit starts (the demo's 1 kHz control process, the worker pools of
``vfkit study``, ``experiment``, ``sweep`` and ``stress``) calls ``bind_to_parent`` first
(a pool through ``init_child``, its initializer). Two mechanisms, so that neither a missed
signal nor another OS leaves an orphan running:

* the OS's parent-death signal: on Linux, ``prctl(PR_SET_PDEATHSIG, SIGTERM)``, so the
  kernel sends the child SIGTERM the moment its parent dies (SIGKILL of the parent
  included). A parent that died *before* the child ran prctl is caught by comparing
  ``os.getppid()`` with the parent's pid recorded before the child was started. (Linux
  sends the signal when the *thread* that started the child ends: vfkit starts its
  processes from the main thread, which lives as long as the process.)
* a watcher, everywhere (macOS, the BSDs): a daemon thread that looks at ``os.getppid()``
  every ``POLL_S`` s; when the parent is gone (the child was re-parented) it sends the
  child SIGTERM (where the parent-death signal was not set), and if the child is still
  running ``GRACE_S`` s later it ends it with ``os._exit``.

SIGTERM then ends the child the way its own code stops: the control process unwinds and
closes its shared memory, a pool worker unwinds its trial (no half-written temporary file
is left, ``vfkit.fileio.atomic_path``) and exits.

In the parent, a CLI run (``vfkit.cli.main``) turns SIGTERM into ``Terminated`` (a
``KeyboardInterrupt``), so ``kill PID``, systemd, docker or a supervisor stop vfkit as
Ctrl-C does: the pools are stopped, what finished is kept, the demo stops its control
process, and the exit status is 143 (128 + SIGTERM).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

#: prctl option: the signal the kernel sends this process when its parent dies (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: how often the watcher thread looks at the parent (s)
POLL_S = 0.25
#: an orphan asked to stop (SIGTERM) and still running after this long ends at once (s)
GRACE_S = 3.0
#: ``RunInterruptedError.reason`` of a run stopped by SIGTERM
TERMINATED = "terminated (SIGTERM)"
#: exit status of a run stopped by SIGTERM (as the signal's default action gives)
EXIT_TERMINATED = 128 + int(signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """SIGTERM received by a CLI run: raised in its main thread, where it is handled as
    Ctrl-C is (it is a ``KeyboardInterrupt``), with ``TERMINATED`` as the reason."""


def stop_reason(exc: BaseException) -> str:
    """The ``RunInterruptedError`` reason for a ``KeyboardInterrupt``: Ctrl-C or SIGTERM."""
    return TERMINATED if isinstance(exc, Terminated) else "interrupted"


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux only);
    whether that was set."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def _orphaned(parent_pid: int) -> bool:
    return os.getppid() != parent_pid


def watch_parent(
    parent_pid: int, *, signal_self: bool = True, poll_s: float = POLL_S, grace_s: float = GRACE_S
) -> threading.Thread:
    """Start the daemon thread that ends this process once ``parent_pid`` is no longer its
    parent: SIGTERM to itself (unless ``signal_self`` is False: the kernel's parent-death
    signal already went), then ``os._exit`` if it still runs ``grace_s`` later."""

    def watch() -> None:
        while not _orphaned(parent_pid):
            time.sleep(poll_s)
        if signal_self:
            try:
                os.kill(os.getpid(), signal.SIGTERM)
            except OSError:
                pass
        time.sleep(grace_s)
        os._exit(EXIT_TERMINATED)

    th = threading.Thread(target=watch, name="vfkit-parent-watch", daemon=True)
    th.start()
    return th


def bind_to_parent(parent_pid: int) -> None:
    """Make this (child) process end when ``parent_pid``, the process that started it,
    ends: the parent-death signal (Linux), the check that the parent did not die before it
    was set, and the watcher thread. Call it first thing in the child; ``parent_pid`` is
    ``os.getpid()`` of the parent, taken before the child was started."""
    pdeath = set_parent_death_signal(signal.SIGTERM)
    if _orphaned(parent_pid):  # the parent died before prctl ran: no signal will come
        os._exit(EXIT_TERMINATED)
    watch_parent(parent_pid, signal_self=not pdeath)


def init_child(parent_pid: int, initializer: Callable[..., Any] | None = None, *initargs: Any) -> None:
    """A process pool's initializer: SIGTERM back at its default (a forked worker inherits
    the CLI's handler), ``bind_to_parent``, then ``initializer(*initargs)``. Use it as
    ``ProcessPoolExecutor(..., initializer=init_child, initargs=(os.getpid(), init, ...))``."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    bind_to_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


def stop_pool(ex: Any) -> None:
    """Stop a ``ProcessPoolExecutor``'s workers now (not after their current task):
    terminate, then reap (``vfkit study``, ``experiment`` and ``sweep`` on a stop)."""
    procs = list(getattr(ex, "_processes", {}).values())
    for p in procs:
        try:
            p.terminate()
        except Exception:  # noqa: BLE001 - already gone
            pass
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.join(timeout=1.0)


@contextmanager
def worker_pool(jobs: int, initializer: Callable[[], Any] | None = None) -> Iterator[Any]:
    """A ``ProcessPoolExecutor`` of ``jobs`` forked workers (spawned where there is no fork)
    that end with this process (``init_child``, then ``initializer()`` in each). An exception
    in the block stops the workers at once (``stop_pool``) and goes on; else the pool is shut
    down once its tasks are done (``vfkit study``, ``experiment``, ``sweep``, the servo table)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
    initargs = (os.getpid(),) if initializer is None else (os.getpid(), initializer)
    ex = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=init_child, initargs=initargs)
    try:
        yield ex
    except BaseException:
        stop_pool(ex)
        raise
    ex.shutdown(wait=True)


def end_process(proc: Any, *, grace_s: float = 5.0, timeout_s: float = 5.0) -> None:
    """Wait up to ``grace_s`` for a child process to end by itself, then terminate it and
    wait up to ``timeout_s`` (the demo's control process, the servers' child processes)."""
    proc.join(timeout=grace_s)
    if proc.is_alive():
        proc.terminate()
        proc.join(timeout=timeout_s)


def stop_child(proc: Any, conn: Any, *, lock: Any = None) -> None:
    """Ask a child process to stop over its pipe (``("stop",)``; a broken pipe is fine), end
    it (``end_process``) and close the pipe. ``lock``: held while sending, when others write
    on the same pipe."""
    try:
        with lock if lock is not None else contextlib.nullcontext():
            conn.send(("stop",))
    except (OSError, ValueError):
        pass
    end_process(proc)
    conn.close()


#: how long after a signal's exception was swallowed by a finalizer it is delivered again (s)
REDELIVER_S = 0.001
#: the ``sys.unraisablehook`` that was there when ``_swallowed_signal_hook`` went in
_previous_hook: Callable[[Any], Any] = sys.__unraisablehook__


def _swallowed_signal_hook(unraisable: Any) -> None:
    """``sys.unraisablehook``: an exception raised by a signal handler while a finalizer
    (``__del__``, a weakref callback) ran is swallowed by Python, which prints "Exception
    ignored in ..." and carries on as if the signal had not come. Such an exception is
    not reported; its signal is delivered again, from a timer thread ``REDELIVER_S``
    later, to the handler that raised it, which then raises in the code that runs next.
    Anything else goes to the hook that was there before."""
    origin = getattr(unraisable.exc_value, "_vfkit_signal", None)
    if origin is None:
        _previous_hook(unraisable)
        return
    signum, handler = origin
    try:
        signal.signal(signum, handler)  # back, if the handler had moved itself aside
    except ValueError:  # not the main thread (a finalizer run by another thread's GC)
        pass
    t = threading.Thread(target=_redeliver, args=(signum, threading.main_thread().ident), daemon=True)
    t.start()


def _in_hook(frame: Any) -> bool:
    """Whether ``frame`` (a thread's innermost) runs inside ``_swallowed_signal_hook``."""
    while frame is not None:
        if frame.f_code is _swallowed_signal_hook.__code__:
            return True
        frame = frame.f_back
    return False


def _redeliver(signum: int, main_ident: int | None, *, give_up_s: float = 10.0) -> None:
    """Send ``signum`` again once the main thread has left ``_swallowed_signal_hook`` (a
    signal handled while the hook itself runs would raise in the hook, where Python drops it
    for good), checked every ``REDELIVER_S``; after ``give_up_s`` it is sent anyway."""
    deadline = time.monotonic() + give_up_s
    while time.monotonic() < deadline:
        time.sleep(REDELIVER_S)
        frame = sys._current_frames().get(main_ident) if main_ident is not None else None
        if not _in_hook(frame):
            break
    os.kill(os.getpid(), signum)


def raise_from_signal(exc: BaseException, signum: int, handler: Callable[[int, Any], Any]) -> NoReturn:
    """Raise ``exc`` from the signal handler ``handler`` (running for ``signum``) so that
    it is never lost. Python runs a signal's handler at the next bytecode of the main
    thread, which may be inside a finalizer; an exception raised there would be printed
    and dropped (the process would carry on, its stop forgotten). ``sys.unraisablehook``
    catches that case and delivers the signal again (``_swallowed_signal_hook``; put in
    place here, each time it is not the one in place, e.g. after a test runner swapped it)."""
    global _previous_hook
    if sys.unraisablehook is not _swallowed_signal_hook:
        _previous_hook = sys.unraisablehook
        sys.unraisablehook = _swallowed_signal_hook
    exc._vfkit_signal = (signum, handler)  # type: ignore[attr-defined]
    raise exc


def _already_stopping(signum: int, frame: Any) -> None:
    """A further SIGTERM while the first one's stop is under way: let that stop finish."""


def _raise_terminated(signum: int, frame: Any) -> None:
    signal.signal(signal.SIGTERM, _already_stopping)
    raise_from_signal(Terminated(), signum, _raise_terminated)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise_from_signal(KeyboardInterrupt(), signum, _raise_interrupt)


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """In the block, SIGTERM raises ``Terminated`` in the main thread (once: a second
    SIGTERM lets the stop finish), and Ctrl-C (SIGINT, where Python's own handler is set)
    raises ``KeyboardInterrupt`` as usual; neither is lost if it lands in a finalizer
    (``raise_from_signal``). The previous handlers are back afterwards. Outside the main
    thread (where no handler can be set) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    old_int = signal.getsignal(signal.SIGINT)
    if old_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
        if old_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, old_int)
