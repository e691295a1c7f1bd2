"""Where the live node's and the stand-ins' threads run (the ``[ros2]`` keys ``cpu``,
``rt_priority`` and ``fakes_cpu``; docs/ros2.md, *Timing*).

A real-time deployment gives the 1 kHz loop a core of its own and a real-time priority.
``RealtimeRunner`` does that for the loop thread (``cpu``, ``rt_priority``); the node's
Cyclone DDS threads (``recv``, ``tev``, ``gc``, ``dq.*``: C threads, started with the
participant; Fast DDS's ``dds.*`` with the rclpy transport) keep the normal scheduler; the
receive thread is moved here to the *other* CPUs, so that the loop's busy wait before each
release never keeps it from a sample, and with ``rt_priority`` it gets SCHED_FIFO one below
the loop (a master sample reaches the reader's cache as it arrives, not when the stand-ins'
time slices end). The stand-ins are placed as a whole (``fakes_cpu``, ``fakes_rt_priority``:
as the real devices' own real-time controllers, they then keep their 1 kHz whatever else the
machine runs).

``lock_memory`` locks every page of the process in RAM (``mlockall``), as real-time
processes do: on this project's VM the kernel's DAMON page-out (``kdamond``) drops pages it
finds cold, file-backed ones included (the interpreter's, numpy's, numba's and Cyclone's
code), and a cycle that touches such a page again waits for it to be read back.

Best effort, as ``RealtimeRunner``: what was refused is said, never fatal. Linux only
(``os.sched_setaffinity``); elsewhere nothing happens and the note says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import resource
import threading

#: mlockall(2) flags (Linux)
MCL_CURRENT, MCL_FUTURE = 1, 2

#: Cyclone DDS's receive thread(s), by thread name (``recv``; ``recvUC``/``recvMC`` with
#: several receive threads)
RECV_THREADS = ("recv", "recvUC", "recvMC")
#: Fast DDS's receive threads (the rclpy transport on rmw_fastrtps_cpp), by name prefix:
#: ``dds.udp.PORT``, ``dds.shm.PORT`` (not its watchdog ``dds.shm.wdog``)
RECV_PREFIXES = ("dds.udp.", "dds.shm.")


def _is_recv(name: str) -> bool:
    return name in RECV_THREADS or (name.startswith(RECV_PREFIXES) and name[-1].isdigit())


def _threads() -> list[tuple[int, str]]:
    """(tid, name) of every thread of this process."""
    out = []
    for t in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{t}/comm") as f:
                out.append((int(t), f.read().strip()))
        except OSError:  # the thread ended meanwhile
            continue
    return out


def pin_process(cpu: int | None) -> str:
    """Pin every thread of this process to ``cpu`` (call it before the participant exists,
    so that the threads made later inherit it too); what was done."""
    if cpu is None:
        return ""
    if not hasattr(os, "sched_setaffinity"):
        return "CPU pinning not available here"
    try:
        for tid, _ in _threads():
            os.sched_setaffinity(tid, {cpu})
    except OSError as exc:
        return f"pinning to CPU {cpu} refused ({exc.strerror})"
    return f"pinned to CPU {cpu}"


def fifo_process(rt_priority: int) -> str:
    """SCHED_FIFO at ``rt_priority`` for every thread of this process (0: nothing); what
    was done. (SCHED_FIFO tasks of one priority do not preempt each other: give two
    processes on one CPU different priorities.)"""
    if not rt_priority:
        return ""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not available here"
    try:
        for tid, _ in _threads():
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(rt_priority))
    except OSError as exc:
        return f"SCHED_FIFO refused ({exc.strerror})"
    return f"SCHED_FIFO priority {rt_priority}"


def dds_threads_elsewhere(cpu: int | None, rt_priority: int) -> str:
    """Move the DDS receive thread off ``cpu`` (the loop's); with ``rt_priority`` give it
    SCHED_FIFO ``rt_priority - 1`` (at least 1); what was done. The other DDS threads
    (discovery, heartbeats, acknowledgements) keep the normal scheduler on any CPU: pinned
    beside real-time stand-ins they were seen to starve, and discovery then took 30 s."""
    if cpu is None and not rt_priority:
        return ""
    if not hasattr(os, "sched_setaffinity"):
        return "DDS thread placement not available here"
    me = threading.get_native_id()
    notes = []
    recv = [tid for tid, name in _threads() if tid != me and _is_recv(name)]
    if cpu is not None:
        rest = os.sched_getaffinity(0) - {cpu} or set(range(os.cpu_count() or 1)) - {cpu}
        if not rest:
            notes.append(f"DDS receive thread left on CPU {cpu} (no other CPU)")
        else:
            try:
                for tid in recv:
                    os.sched_setaffinity(tid, rest)
                notes.append(f"DDS receive thread on CPU {','.join(map(str, sorted(rest)))}")
            except OSError as exc:
                notes.append(f"moving the DDS receive thread refused ({exc.strerror})")
    if rt_priority:
        prio = max(1, rt_priority - 1)
        try:
            for tid in recv:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            if recv:
                notes.append(f"DDS receive thread SCHED_FIFO priority {prio}")
        except OSError as exc:
            notes.append(f"SCHED_FIFO for the DDS receive thread refused ({exc.strerror})")
    return "; ".join(notes)


def lock_memory(on: bool) -> str:
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: every page mapped now and later stays in RAM
    (``on`` False: nothing); what was done. Only with an unlimited ``RLIMIT_MEMLOCK`` (root,
    CAP_IPC_LOCK or ``memlock unlimited`` in limits.conf): under a finite limit, later
    allocations past it would fail, so the lock is not asked for and the note says why."""
    if not on:
        return ""
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and os.geteuid() != 0:
        return f"memory not locked (RLIMIT_MEMLOCK {soft} bytes; allow 'memlock unlimited')"
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            return f"memory lock refused ({os.strerror(err)})"
    except (OSError, AttributeError) as exc:
        return f"memory lock not available here ({exc})"
    return "memory locked (mlockall)"
