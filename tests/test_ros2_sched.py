"""The ``[ros2]`` scheduling keys (``cpu``, ``rt_priority``, ``fakes_cpu``,
``fakes_rt_priority``; vfkit.ros2.sched): checked as config, off by default, and applied in a
child process (never to the test's own threads): best effort, said either way."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from vfkit.errors import ConfigError
from vfkit.ros2.config import Ros2Config, config_from_table


def test_off_by_default_and_checked():
    c = Ros2Config()
    assert (c.cpu, c.rt_priority, c.fakes_cpu, c.fakes_rt_priority) == (None, 0, None, 0)
    c = config_from_table({"cpu": 1, "rt_priority": 50, "fakes_cpu": 0, "fakes_rt_priority": 40})
    assert (c.cpu, c.rt_priority, c.fakes_cpu, c.fakes_rt_priority) == (1, 50, 0, 40)
    for bad in ({"cpu": -1}, {"cpu": 1.0}, {"fakes_cpu": True}, {"rt_priority": 100}, {"fakes_rt_priority": 99},
                {"rt_priority": 10, "spin_us": 950.0}):
        with pytest.raises(ConfigError):
            config_from_table(bad)


CHILD = r"""
import json, os, threading
from vfkit.ros2 import sched
out = {"pin": sched.pin_process(0)}
ev = threading.Event()  # a thread named as Cyclone's receive thread
t = threading.Thread(target=ev.wait, daemon=True)
t.start()
with open(f"/proc/self/task/{t.native_id}/comm", "w") as f:
    f.write("recv")
out["affinity_main"] = sorted(os.sched_getaffinity(0))
os.sched_setaffinity(0, set(range(os.cpu_count())))
out["dds"] = sched.dds_threads_elsewhere(0, 0)
out["affinity_recv"] = sorted(os.sched_getaffinity(t.native_id))
out["none"] = sched.dds_threads_elsewhere(None, 0) + sched.pin_process(None) + sched.fifo_process(0)
ev.set()
print(json.dumps(out))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2, reason="2 CPUs")
def test_placement_in_a_child_process():
    r = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["pin"] == "pinned to CPU 0" and out["affinity_main"] == [0]
    assert out["dds"].startswith("DDS receive thread on CPU ") and 0 not in out["affinity_recv"]
    assert out["none"] == ""  # nothing asked, nothing done


def test_lock_memory_is_checked_and_says_what_it_did():
    assert Ros2Config().lock_memory is False
    assert config_from_table({"lock_memory": True}).lock_memory is True
    for bad in (1, "yes", 0.0):
        with pytest.raises(ConfigError, match="lock_memory"):
            config_from_table({"lock_memory": bad})
    # in a child process (a locked test runner would keep its pages for the rest of the suite)
    code = (
        "from vfkit.ros2 import sched; import resource\n"
        "assert sched.lock_memory(False) == ''\n"
        "note = sched.lock_memory(True)\n"
        "print(note)\n"
        "import numpy as np; a = np.ones(1 << 20); assert a.sum() == 1 << 20  # allocations go on\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    note = out.stdout.strip()
    assert note == "memory locked (mlockall)" or note.startswith(("memory not locked", "memory lock refused")), note
    if os.geteuid() == 0:
        assert note == "memory locked (mlockall)"


def test_the_receive_threads_are_cyclones_and_fast_ddss_by_name():
    """Cyclone's ``recv`` threads and, with the rclpy transport, Fast DDS's UDP and shared
    memory receive threads (by port) are moved; their other threads are not."""
    from vfkit.ros2.sched import _is_recv

    assert all(_is_recv(n) for n in ("recv", "recvUC", "recvMC", "dds.udp.7400", "dds.shm.30161"))
    assert not any(_is_recv(n) for n in ("tev", "gc", "dq.builtins", "dds.shm.wdog", "dds.ev.0", "dds.asyn.0.1",
                                         "python"))
