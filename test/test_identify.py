"""Identification of off-benchmark actuators (fdi_ros.identification) and its checks.

The recovery class simulates soft-model actuators whose inertias, gear stiffness and
damping, frictions, motor constant and velocity-loop constants differ from the benchmark's
by 30–60 % (fixed seeds) and requires every parameter the identification declares
identified to lie within its stated 95 % interval. The torque parameters are compared
with their identifiable value, true × Kq_prior/Kq_true (the torque scale is structurally
unidentifiable: parameters.py). The remaining tests cover the statistics and the errors.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fdi_ros.detection.calibrate import required_samples
from fdi_ros.identification.data import IdentificationError, segment_from_arrays
from fdi_ros.identification.diagnostics import effective_samples, nis_band, whiteness
from fdi_ros.identification.fit import Options, identify
from fdi_ros.models.actuator import ActuatorParams
from fdi_ros.sim.actuator_sim import simulate
from fdi_ros.sim.scenario import Scenario

numba = pytest.importorskip("numba")

TORQUE = ("Jm", "Jl", "kg", "dg", "bm", "Qcm", "Qcl")
B = ActuatorParams()


def recording(plant, duration, seed, load):
    rng = np.random.default_rng(seed)
    ref, t = [(0.0, 0.0)], 0.5
    while t < duration - 0.3:
        ref.append((t, float(rng.uniform(0.02, 0.15) * rng.choice([-1, 1]))))
        t += rng.uniform(0.6, 1.5)
    sc = Scenario(name=f"id{seed}", model="soft", duration=duration, reference=tuple(ref),
                  F_a=0.0, F_s=0.0, Q_l=load, load_on=0.3 * duration, load_off=0.7 * duration,
                  sigma_n=0.3, sigma_s=0.002, sigma_d=1.0, seed=seed)
    sim = simulate(sc, plant)
    return segment_from_arrays(sc.name, sim.t, sim.n_m_meas, sim.s_m_meas, sim.n_ref, plant.alpha)


#: off-benchmark actuators: every factor is 0.4–0.7 or 1.3–1.6
ACTUATORS = {
    "heavy_soft_gear": dict(Jm=1.4, Jl=1.5, kg=0.6, dg=1.5, bm=1.6, Qcm=0.6, Qcl=1.4, Kq=0.7,
                            Kr=1.35, taui=0.65, tauf=1.5),
}


@pytest.fixture(scope="module", params=sorted(ACTUATORS))
def fitted(request):
    f = ACTUATORS[request.param]
    true = B.with_(**{k: getattr(B, k) * v for k, v in f.items()})
    segs = [recording(true, 30.0, 11, 40.0)]
    res = identify(segs, B, Options(max_nfev=25))
    return true, res


class TestOffBenchmarkActuators:
    def test_identified_parameters_within_their_intervals(self, fitted):
        true, res = fitted
        scale = B.Kq / true.Kq
        identified = [p for p in res.params if p.status == "identified"]
        assert len(identified) >= 6, [(p.name, p.status, p.note) for p in res.params]
        # all at once: the stated 95 % intervals widened to simultaneous ones (Bonferroni,
        # 1 − 0.05/n each); n separate 95 % intervals all cover with only 0.95ⁿ
        from scipy.stats import norm
        z = norm.ppf(1 - 0.025 / len(identified)) / 1.96
        misses = []
        for p in identified:
            target = getattr(true, p.name) * (scale if p.name in TORQUE else 1.0)
            lo = p.value * (p.lo / p.value) ** z
            hi = p.value * (p.hi / p.value) ** z
            if not lo <= target <= hi:
                misses.append((p.name, target, p.value, p.lo, p.hi))
        assert not misses, misses

    def test_held_parameters_are_at_their_prior_and_said_so(self, fitted):
        _, res = fitted
        for p in res.params:
            if p.status != "identified":
                assert p.value == p.prior and p.note
        assert {p.name for p in res.params if p.status == "structural"} == {"Kq", "imax"}

    def test_noise_levels(self, fitted):
        _, res = fitted
        sn, ss, sd = res.sigma
        # σ_s is sharp; σ_n within 25 %; σ_d also takes up what the parameters held at a
        # wrong prior leave unexplained (it only grows: 1.75 here), so it is bounded below only
        assert abs(ss / 0.002 - 1) < 0.1
        assert abs(sn / 0.3 - 1) < 0.25 and sd > 0.85

    def test_torque_scale_is_reported_singular(self, fitted):
        _, res = fitted
        # the weakest direction of the Jacobian extended by Kq and imax is a scale symmetry
        assert any(r < 2e-2 and len({"Kr", "Kq", "imax"} & set(d)) >= 2
                   for r, d in res.singular_directions), res.singular_directions


class TestStatistics:
    def test_whiteness_of_white_and_coloured(self):
        rng = np.random.default_rng(0)
        e = rng.standard_normal(5000)
        w = whiteness(e)
        assert w["white"] and w["fraction_outside"] <= 0.2
        ar = np.zeros(5000)
        for k in range(1, 5000):
            ar[k] = 0.6 * ar[k - 1] + e[k]
        assert not whiteness(ar)["white"]

    def test_nis_band(self):
        rng = np.random.default_rng(1)
        nis = (rng.standard_normal((4000, 2)) ** 2).sum(1)
        assert nis_band(nis)["inside"]
        assert not nis_band(1.3 * nis)["inside"]

    def test_effective_samples_of_ar1(self):
        rng = np.random.default_rng(2)
        x = np.zeros(20000)
        for k in range(1, len(x)):
            x[k] = 0.8 * x[k - 1] + rng.standard_normal()
        # n (1 − ρ)/(1 + ρ) = n/9 for ρ = 0.8
        assert abs(effective_samples(x) / (len(x) / 9) - 1) < 0.3

    def test_run_exceedance_bound(self):
        from fdi_ros.detection.calibrate import run_exceedance_bound, sufficiency
        # 16 runs: the largest maximum is exceeded by a new run with probability ≤ 17 %
        assert abs(run_exceedance_bound(16, 0.05) - (1 - 0.05 ** (1 / 16))) < 1e-12
        assert 0.170 < run_exceedance_bound(16, 0.05) < 0.171
        assert run_exceedance_bound(0, 0.05) == 1.0
        info = {"n_eff": {"actuator_current": 300.0}, "samples": 4000,
                "per_run": [{"max": {"actuator_current": v}} for v in (0.2, 0.9, 0.5)]}
        lines = sufficiency(info, 1e-4, 0.05)
        assert len(lines) == 2 and not lines[0][1]
        assert "largest of 3" in lines[1][2] and "0.9, 0.5, 0.2" in lines[1][2] and "0.63" in lines[1][2]

    def test_required_samples(self):
        assert required_samples(1e-4, 0.05) == math.ceil(math.log(0.05) / math.log(1 - 1e-4))
        assert required_samples(1e-4, 0.05) == 29956
        with pytest.raises(ValueError, match="false-alarm rate"):
            required_samples(0.0, 0.05)


class TestBadInput:
    def _arrays(self, n=400):
        t = np.arange(n) * 0.01
        return t, np.zeros(n), np.zeros(n), np.zeros(n)

    def test_nan(self):
        t, a, b, c = self._arrays()
        a[50] = np.nan
        with pytest.raises(IdentificationError, match="NaN"):
            segment_from_arrays("x", t, a, b, c, 0.978)

    def test_irregular_stamps(self):
        t, a, b, c = self._arrays()
        t[100:] += 0.05
        with pytest.raises(IdentificationError, match="not uniform"):
            segment_from_arrays("x", t, a, b, c, 0.978)

    def test_too_short(self):
        t, a, b, c = self._arrays(50)
        with pytest.raises(IdentificationError, match="at least"):
            segment_from_arrays("x", t, a, b, c, 0.978)

    def test_unknown_free_parameter(self):
        seg = segment_from_arrays("x", *self._arrays(), 0.978)
        with pytest.raises(ValueError, match="free parameters"):
            identify([seg], B, Options(free=("Jm", "beta")))

    def test_cli_errors_are_one_line(self, tmp_path, capsys):
        from fdi_ros.tools.identify import main
        assert main([str(tmp_path / "missing_bag")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "does not exist" in err[0]
        assert main(["x", "--model", "linear"]) == 2
        assert "only 'soft'" in capsys.readouterr().err

    def test_faulty_bag_refused(self, capsys):
        from fdi_ros.tools.identify import main
        assert main(["bags/set3"]) == 2
        assert "fault" in capsys.readouterr().err


# --------------------------------------------------------------------------- robot topics
ARM = ["shoulder_pan", "shoulder_lift", "elbow_motor", "elbow", "wrist_1", "wrist_2", "wrist_3"]
ORDERS = [[3, 0, 6, 2, 5, 1, 4], [2, 4, 0, 3, 6, 5, 1], [6, 5, 4, 3, 2, 1, 0]]
EXAMPLE = "bags/example_actuator"
FLEET_YAML = """\
/**/fleet:
  ros__parameters:
    joint_states_topic: /joint_states
    command_topic: /joint_speed_commands
    command_array_topic: /forward_velocity_controller/commands
    actuators: [shoulder, elbow]
    shoulder:
      motor_joint: shoulder_pan
      servo_joint: shoulder_lift
    elbow:
      motor_joint: elbow_motor
      servo_joint: elbow
      command: {type: array, index: 4}
      preset: my_actuator_not_identified_yet
"""


def write_robot_bag(src, dst):
    """The samples of the bag-interface bag ``src`` as a 7-joint arm records them: one
    /joint_states with all joints (name order changing between messages, every array
    full), the elbow's speed command at index 4 of a Float64MultiArray logged 1 ms before
    the measurement it is in force at, and as velocity[elbow_motor] of a 3-joint
    JointState on /joint_speed_commands (its own order)."""
    from rosbags.rosbag2 import Writer
    from fdi_ros.bagio.actuator_bag import JS_TYPE, _typestore, joint_state, read_actuator_bag

    d = read_actuator_bag(src)
    ts = _typestore()
    Arr = ts.types["std_msgs/msg/Float64MultiArray"]
    Layout = ts.types["std_msgs/msg/MultiArrayLayout"]
    rng = np.random.default_rng(3)
    with Writer(dst, version=9) as w:
        c_js = w.add_connection("/joint_states", JS_TYPE, typestore=ts)
        c_arr = w.add_connection("/forward_velocity_controller/commands",
                                 "std_msgs/msg/Float64MultiArray", typestore=ts)
        c_cmd = w.add_connection("/joint_speed_commands", JS_TYPE, typestore=ts)
        for k in range(len(d.t)):
            t_ns = d.t0_ns + int(round(d.t[k] * 1e9))
            data = rng.uniform(-1, 1, 7)
            data[4] = d.n_ref[k]
            w.write(c_arr, t_ns - 1_000_000, ts.serialize_cdr(
                Arr(layout=Layout(dim=[], data_offset=0), data=data), "std_msgs/msg/Float64MultiArray"))
            m = joint_state(ts, t_ns, "", ["wrist_1", "elbow_motor", "shoulder_pan"], [],
                            [0.1, d.n_ref[k], -0.2])
            w.write(c_cmd, t_ns, ts.serialize_cdr(m, JS_TYPE))
            pos, vel = rng.uniform(-1, 1, 7), rng.uniform(-5, 5, 7)
            vel[2], pos[3] = d.n_m[k], d.s_m[k]
            o = ORDERS[(k // 700) % 3]
            m = joint_state(ts, t_ns, "", [ARM[i] for i in o], pos[o], vel[o], rng.normal(size=7))
            w.write(c_js, t_ns, ts.serialize_cdr(m, JS_TYPE))
    return dst


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """ident_1 and cal_set4_0 of the worked example as robot bags, and the fleet YAML."""
    d = tmp_path_factory.mktemp("robot")
    (d / "arm.yaml").write_text(FLEET_YAML)
    return {"dir": d, "yaml": str(d / "arm.yaml"),
            "ident": str(write_robot_bag(f"{EXAMPLE}/ident_1", d / "ident_1")),
            "cal": str(write_robot_bag(f"{EXAMPLE}/cal_set4_0", d / "cal_set4_0"))}


class TestRobotTopics:
    def test_node_defaults_agree(self):
        pytest.importorskip("rclpy")
        from fdi_ros.identification.topics import NODE_TOPICS
        from fdi_ros.nodes.fleet import NODE_PARAMS
        assert NODE_TOPICS == {k: NODE_PARAMS[k][0] for k in NODE_TOPICS}

    @pytest.mark.parametrize("how", ["array_by_file", "joint_state_by_options"])
    def test_same_samples_as_the_bag_interface(self, robot, how):
        from fdi_ros.identification.data import load_recordings
        from fdi_ros.identification.topics import topic_map
        if how == "array_by_file":
            tm = topic_map(robot["yaml"], "elbow")
            assert tm.uses_array and tm.command.index == 4
        else:
            tm = topic_map(None, None, joint_states_topic="/joint_states",
                           command_topic="joint_speed_commands", motor_joint="elbow_motor",
                           servo_joint="elbow")
            assert not tm.uses_array and tm.command.joint == "elbow_motor"
        (a,) = load_recordings([robot["ident"]], topics=tm)
        (b,) = load_recordings([f"{EXAMPLE}/ident_1"])
        assert a.T == b.T and len(a.u) == len(b.u) == 3000
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.u, b.u)

    def test_identify_gives_the_same_estimates(self, robot, tmp_path, capsys):
        from fdi_ros.tools.identify import main
        common = ["--free", "Jm,Jl,kg,Kr,taui,tauf", "--threads", "2"]
        assert main([robot["ident"], "--params-file", robot["yaml"], "--actuator", "elbow",
                     "--out", str(tmp_path / "robot.yaml"), *common]) == 0
        out_robot = capsys.readouterr().out
        assert main([f"{EXAMPLE}/ident_1", "--out", str(tmp_path / "iface.yaml"), *common]) == 0
        out_iface = capsys.readouterr().out

        def estimates(text):
            return [ln for ln in text.splitlines()
                    if ln.strip().startswith(("Jm", "Jl", "kg", "Kr", "taui", "tauf", "sigma", "σ"))]
        assert "data[4] of /forward_velocity_controller/commands" in out_robot
        assert estimates(out_robot) and estimates(out_robot) == estimates(out_iface)
        import yaml
        p = [yaml.safe_load((tmp_path / f).read_text()) for f in ("robot.yaml", "iface.yaml")]
        plant = [next(iter(q.values()))["ros__parameters"]["plant"] for q in p]
        assert plant[0] == plant[1]

    def test_calibrate_same_thresholds(self, robot, tmp_path, capsys):
        from fdi_ros.tools.calibrate import main
        args = ["--estimator", "ekf_nl", "--jobs", "1"]
        assert main([*args, "--bags", robot["cal"], "--params-file", robot["yaml"],
                     "--actuator", "elbow", "--out", str(tmp_path / "r.yaml")]) == 0
        assert main([*args, "--bags", f"{EXAMPLE}/cal_set4_0", "--out", str(tmp_path / "i.yaml")]) == 0
        out = capsys.readouterr().out
        lines = [ln for ln in out.splitlines() if ": rule " in ln]
        assert len(lines) == 4 and [ln.split(" (max")[0] for ln in lines[:2]] == \
            [ln.split(" (max")[0] for ln in lines[2:]]

    def test_mapping_errors_name_the_parameter(self, robot, tmp_path, capsys):
        from fdi_ros.identification.data import load_recordings
        from fdi_ros.identification.topics import TopicMapError, topic_map
        with pytest.raises(TopicMapError, match="--actuator: the parameter file lists"):
            topic_map(robot["yaml"])
        with pytest.raises(TopicMapError, match="'elbow' is not in|'knee' is not in"):
            topic_map(robot["yaml"], "knee")
        with pytest.raises(TopicMapError, match="elbow.command.index"):
            topic_map(robot["yaml"], "elbow", **{"command.index": -1})
        with pytest.raises(TopicMapError, match="give one"):
            topic_map(None, None, **{"command.index": 1, "command.joint": "x"})
        bad = tmp_path / "bad.yaml"
        bad.write_text(FLEET_YAML.replace("servo_joint: elbow", "servo_jiont: elbow"))
        with pytest.raises(TopicMapError, match="elbow.servo_jiont"):
            topic_map(str(bad), "elbow")
        tm = topic_map(robot["yaml"], "elbow", servo_joint="knee")
        with pytest.raises(IdentificationError, match="no joint 'knee' in joint_states name"):
            load_recordings([robot["ident"]], topics=tm)
        tm = topic_map(robot["yaml"], "elbow", joint_states_topic="/arm/joint_states")
        with pytest.raises(IdentificationError, match="no /arm/joint_states topic"):
            load_recordings([robot["ident"]], topics=tm)
        from fdi_ros.tools.identify import main
        assert main([robot["ident"], "--params-file", robot["yaml"]]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--actuator" in err[0]

    def test_options_are_the_node_parameters(self, capsys):
        import argparse
        from fdi_ros.identification.topics import add_topic_args, topics_from_args
        ap = argparse.ArgumentParser()
        add_topic_args(ap)
        assert topics_from_args(ap.parse_args([])) is None      # the bag interface
        tm = topics_from_args(ap.parse_args(
            ["--joint-states-topic", "joint_states", "--motor-joint", "elbow_motor", "--servo-joint",
             "elbow", "--command-array-topic", "/forward_velocity_controller/commands",
             "--command-index", "4"]))
        assert (tm.joint_states_topic, tm.motor_joint, tm.servo_joint, tm.uses_array,
                tm.command.index, tm.command_array_topic) == \
            ("/joint_states", "elbow_motor", "elbow", True, 4, "/forward_velocity_controller/commands")
        from fdi_ros.tools.calibrate import main
        assert main(["--params-file", "missing.yaml", "--out", "unused.yaml"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--params-file: cannot read parameter file missing.yaml" in err[0]
        assert main(["--motor-joint", "elbow_motor", "--out", "unused.yaml"]) == 2
        assert "give --bags" in capsys.readouterr().err
