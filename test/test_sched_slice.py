"""The normal scheduler's slice request (``nodes._common.set_slice``, ``apply_sched``): set on
the calling thread, read back by the kernel, inherited by threads started after it, and
left alone at 0. Runs in a worker thread so the test process keeps its own slice. Skipped
only where the kernel has no custom slices (before Linux 6.12) or no /proc/<tid>/sched."""
import os
import threading

import pytest

from fdi_ros.nodes._common import StartupError, apply_sched, check_sched_params, set_slice


def _slice_ns(tid):
    try:
        for line in open(f"/proc/self/task/{tid}/sched"):
            if line.startswith("se.slice"):
                return int(line.split(":")[1])
    except OSError:
        return None
    return None


def _in_thread(fn):
    out = {}

    def run():
        try:
            out["value"] = fn()
        except BaseException as e:       # re-raised in the test's thread
            out["error"] = e
    t = threading.Thread(target=run)
    t.start()
    t.join(30)
    assert not t.is_alive()
    if "error" in out:
        raise out["error"]
    return out["value"]


def test_set_slice_read_back_and_inherited():
    def body():
        me = threading.get_native_id()
        before = _slice_ns(me)
        state = set_slice([0], 250)
        if "not supported" in state or before is None:
            return state, None, None, None
        child = {}
        t = threading.Thread(target=lambda: child.update(ns=_slice_ns(threading.get_native_id())))
        t.start()
        t.join(10)
        after = _slice_ns(me)
        set_slice([0], 0)                        # back to the kernel's default
        return state, before, after, (child.get("ns"), _slice_ns(me))
    state, before, after, rest = _in_thread(body)
    if before is None:
        pytest.skip(f"no custom slice here: {state}")
    assert state == "slice 250 µs"
    assert after == 250_000 and before != 250_000
    child_ns, reset_ns = rest
    assert child_ns == 250_000            # a thread started later inherits it
    assert reset_ns == before             # 0 restores the default


def test_apply_sched_reports_slice_and_zero_leaves_it():
    def body():
        a = apply_sched(0, (), None, 400)
        b = apply_sched(0, (), None, 0)
        ns = _slice_ns(threading.get_native_id())
        set_slice([0], 0)
        return a, b, ns
    a, b, ns = _in_thread(body)
    if "not supported" in a:
        pytest.skip(a)
    assert a == "normal scheduler, slice 400 µs" and b == "normal scheduler"
    if ns is not None:
        assert ns == 400_000


@pytest.mark.parametrize("bad", [1, 99, 100_001, -5, 1.5, True, "100"])
def test_slice_parameter_checked(bad):
    p = {"sched_priority": 0, "cpu_affinity": [], "sched_slice_us": bad}
    with pytest.raises(StartupError, match="sched_slice_us"):
        check_sched_params(p)


@pytest.mark.parametrize("good", [0, 100, 1000, 100_000])
def test_slice_parameter_accepted(good):
    p = {"sched_priority": 0, "cpu_affinity": [], "sched_slice_us": good}
    check_sched_params(p)
    assert p["sched_slice_us"] == good
