"""Launch-free integration test of the rotor: replay → estimator (``rotor`` preset) → detector
(``rotor_detector`` preset) as separate processes and as the composed pair (one process, the
intra-process handoff), ``/diagnostics`` collected in-process.

The estimator runs the rotor preset from ``-p preset:=rotor`` alone (topics
``rotor/displacements`` + ``rotor/shaft`` and ``hardware_id: rotor`` come from the rotor
adapter), the detector the calibrated ``config/rotor_detector.yaml``. Each rotor bag (1 s,
2001 samples at 2 kHz) is replayed at ``RATE`` × real time — below the rate the node pipeline
sustains on a loaded 2-core machine (docs/ROTOR.md, "Speed") so no sample is lost, which is
checked. Per bag: the statuses ``detector: unbalance`` / ``detector: bearing``
(``hardware_id: rotor``) equal the offline run (``evaluation.rotor_detect.run_rotor``) level
for level at every measurement stamp; the unbalance change is ERROR from 0.5–0.55 s on and OK
before 0.5 s, the bearing drop is a bearing ERROR after 0.5 s, the healthy bag raises
nothing. Own ROS domain (conftest), LOCALHOST discovery, waits on conditions with timeouts.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from fdi_ros.nodes.harness import Listener, NodeProcess, status_values  # noqa: E402
from fdi_ros.paramfile import bag_path, config_path, load_params  # noqa: E402

pytestmark = pytest.mark.timeout(180)

RATE = 0.15
TOPICS = "[rotor/displacements, rotor/shaft]"
FAULTS = ("unbalance", "bearing")
BAGS = ("rotor_unbalance_change", "rotor_bearing_drop", "rotor_measured")


def _bag(name):
    try:
        return bag_path(name)
    except FileNotFoundError:
        pytest.skip(f"rotor bag {name} not present (run 'fdi rotor make-bags')")


@pytest.fixture(scope="module")
def offline():
    """Offline reference: the same estimator and detector presets over read_rotor_bag."""
    from fdi_ros.bagio.rotor_bag import read_rotor_bag
    from fdi_ros.evaluation.rotor_detect import run_rotor
    from fdi_ros.nodes.detector import build_detector
    from fdi_ros.nodes.estimator import build_config

    cfg = build_config({"preset": "rotor"})
    det, _ = build_detector({"preset": "rotor_detector"})
    return {b: run_rotor(read_rotor_bag(_bag(b)), cfg, det) for b in BAGS}


@pytest.fixture(scope="module", params=["separate", "pair"])
def rotor_pipe(request, ros_module_env, tmp_path_factory):
    """The rotor nodes as two processes, or as the composed pair (one process, the estimates
    handed to the detector in the process: its default), with the same presets."""
    tmp = tmp_path_factory.mktemp("rotor")
    lis = Listener(estimate_topics=["fdi/estimate"])
    if request.param == "pair":
        procs = {"pair": NodeProcess("pair", ["-p", "estimator:preset:=rotor",
                                              "-p", "estimator:diagnostics_period:=0.2",
                                              "-p", "detector:preset:=rotor_detector"],
                                     log_dir=tmp, name="rotor_pair")}
    else:
        procs = {
            "estimator": NodeProcess("estimator", ["-p", "preset:=rotor", "-p", "diagnostics_period:=0.2"],
                                     log_dir=tmp, name="rotor_estimator"),
            "detector": NodeProcess("detector", ["-p", "preset:=rotor_detector"], log_dir=tmp,
                                    name="rotor_detector"),
        }

    def alive():
        for n, p in procs.items():
            if p.poll() is not None:
                raise AssertionError(f"{n} exited with {p.poll()}:\n{p.output()}")

    def ready():
        alive()
        # estimator and detector publish /diagnostics; the estimate has 2 subscribers
        # (detector + this listener)
        return lis.diag_sub.get_publisher_count() >= 2 and any(
            int(status_values(s).get("estimate_subscribers", "0")) >= 2
            for _, _, s in lis.statuses("estimator: filter"))
    try:
        lis.wait_for(ready, 60, "rotor estimator and detector up and matched")
        yield lis, procs, alive, tmp
    finally:
        codes = {n: p.stop() for n, p in procs.items()}
        lis.close()
    assert all(c == 0 for c in codes.values()), f"nodes did not exit cleanly on SIGINT: {codes}"


def _replay(lis, alive, tmp, name, n_expected):
    bag = _bag(name)
    mark = len(lis.decisions)
    n_est = len(lis.estimates["fdi/estimate"])
    t0 = time.monotonic()
    rp = NodeProcess("replay", ["-p", f"bag:={bag}", "-p", f"rate:={RATE}", "-p", f"topics:={TOPICS}",
                                "-p", "wait_for_subscribers:=1", "-p", f"wait_topics:={TOPICS}",
                                "-p", "progress_period:=0.0"], log_dir=tmp, name=f"replay_{name}")
    rc = rp.wait(60)
    assert rc == 0, f"replay exit code {rc}:\n{rp.output()}"

    def done():
        alive()
        seen = {f: 0 for f in FAULTS}
        for _, _, s in lis.statuses("detector: ", since=mark, source="decisions"):
            if s.level != b"\x03":
                seen[s.name.split(": ", 1)[1]] = seen.get(s.name.split(": ", 1)[1], 0) + 1
        return len(lis.estimates["fdi/estimate"]) - n_est >= n_expected and \
            all(seen[f] >= n_expected for f in FAULTS)
    try:
        lis.wait_for(done, 30, f"{n_expected} diagnostics per fault for {name}")
    except TimeoutError:
        st = lis.statuses("estimator: filter")
        raise AssertionError(f"estimates or diagnostics missing for {name} (samples lost?): "
                             f"estimator status {status_values(st[-1][2]) if st else None}") from None
    wall = time.monotonic() - t0
    seq = {}
    for _, st, s in lis.statuses("detector: ", since=mark, source="decisions"):
        if s.level == b"\x03":
            continue
        assert s.hardware_id == "rotor", s.hardware_id
        v = status_values(s)
        assert float(v["level"]) == s.level[0]
        seq.setdefault(st, {})[s.name.split(": ", 1)[1]] = (s.level[0], v)
    return seq, wall


@pytest.mark.parametrize("name", BAGS)
def test_rotor_bag_through_the_nodes(rotor_pipe, offline, name):
    lis, procs, alive, tmp = rotor_pipe
    ref = offline[name]
    K = len(ref.t)
    seq, wall = _replay(lis, alive, tmp, name, K)
    stamps = [int(s) for s in ref.stamps]
    assert sorted(seq) == stamps, f"{len(seq)} stamps diagnosed vs {K} in the bag"
    names = {n for d in seq.values() for n in d}
    assert names == set(FAULTS), names
    levels = {f: np.array([seq[s][f][0] for s in stamps]) for f in FAULTS}
    for f in FAULTS:      # the nodes = the offline run, sample for sample
        bad = np.flatnonzero(levels[f] != ref.level[f])
        assert not bad.size, (f"{f}: level differs from offline at {bad.size} samples, first "
                              f"t = {ref.t[bad[0]]:.4f} s ({levels[f][bad[0]]} vs {ref.level[f][bad[0]]})")
    t = ref.t
    err = {f: levels[f] == 2 for f in FAULTS}
    first = {f: (float(t[np.argmax(err[f])]) if err[f].any() else None) for f in FAULTS}
    if name == "rotor_unbalance_change":
        assert (levels["unbalance"][t < 0.5] == 0).all(), "unbalance not OK before the change"
        assert first["unbalance"] is not None and 0.5 <= first["unbalance"] < 0.55, first
        assert err["unbalance"][t >= first["unbalance"]].all()
        assert not err["bearing"].any(), "the unbalance change reported as a bearing fault"
        v = seq[stamps[-1]]["unbalance"][1]
        assert float(v["estimate"]) > float(v["threshold"]) > 0       # ‖θ̂‖ > C·σ in kg·m
    elif name == "rotor_bearing_drop":
        assert (levels["bearing"][t < 0.5] == 0).all()
        assert first["bearing"] is not None and 0.5 <= first["bearing"] < 0.75, first
        assert err["bearing"][t >= first["bearing"]].all()
        assert (levels["unbalance"] == 0).all()
    else:
        assert all((levels[f] == 0).all() for f in FAULTS), "the healthy bag raised a status"
    st = [s for _, _, s in lis.statuses("estimator: filter")]
    v = status_values(st[-1])
    if "pair" in procs:           # every estimate of the bag went to the detector in the process
        def handed():
            w = status_values(lis.statuses("estimator: filter")[-1][2])
            return w["intra_process"].startswith("on (/fdi/estimate to /detector") and \
                int(w["intra_process_handed"]) == int(w["intra_process_copies_skipped"]) and \
                int(w["intra_process_handed"]) >= K and w
        v = lis.wait_for(handed, 30, "the pair's handoff counters")
        assert v["intra_process_copies_lost"] == "0", v
    print(f"{name}: {K} samples at {RATE}x ({wall:.1f} s), first ERROR {first}; estimator "
          f"compute_ms_mean {float(v['compute_ms_mean']):.3f} ms, measurements {v['measurements']}")
