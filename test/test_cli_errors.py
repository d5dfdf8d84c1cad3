"""Command-line and parameter errors (issue 19.3): every bad argument, output path, parameter
file and node parameter of the adversarial run ends as one line on stderr with exit code 2,
never a traceback; the silently accepted ones are refused or warned about.

The offline tools run in-process through ``fdi_ros.cli.main`` (stderr captured); the nodes
and the replay run as subprocesses (``python -m fdi_ros.cli …``) in an isolated ROS domain
(``ros_env``). "Unwritable" paths lie under a regular file, which no user (root included)
can create anything in. Each case is a row of docs/RELIABILITY.md, "Command-line and
parameter errors".
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def _cli(capsys, argv):
    from fdi_ros.cli import main

    try:
        rc = main(argv)
    except SystemExit as e:           # argparse's error() exits
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


#: the start-up notice of a cold numba cache (fdi_ros.slowstart), not part of an error
_NOTICE = ("numba is compiling the EKF kernels", ": still compiling (", ": ready after ")


def _lines(err):
    """stderr's lines without blank ones and without the slow-start notice."""
    return [ln for ln in err.splitlines() if ln.strip() and not any(n in ln for n in _NOTICE)]


def _one_line_error(rc, err, needle, code=2):
    lines = _lines(err)
    assert rc == code, (rc, err)
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert "error" in lines[0] and needle in lines[0], (needle, lines[0])
    return lines[0]


def _est_file(path, **plant):
    doc = yaml.safe_load((ROOT / "config/ekf_nl.yaml").read_text())
    doc["/**/estimator"]["ros__parameters"].setdefault("plant", {}).update(plant)
    path.write_text(yaml.safe_dump(doc))
    return str(path)


@pytest.fixture
def afile(tmp_path):
    f = tmp_path / "afile"
    f.write_text("a regular file\n")
    return f


# ----------------------------------------------------------------------------- offline tools
OFFLINE = [
    # (id, argv (AFILE = a regular file, TMP = the test's directory), needle)
    ("eval_json_unwritable", ["eval", "set3", "--json", "AFILE/x.json"], "cannot write AFILE/x.json"),
    ("eval_plots_unwritable", ["eval", "set3", "--plots", "AFILE/plots"], "cannot create directory"),
    ("eval_mc_set0", ["eval", "--monte-carlo", "2", "--set", "0"], "argument --set"),
    ("eval_mc_set99", ["eval", "--monte-carlo", "2", "--set", "99"], "argument --set"),
    ("eval_mc_jobs", ["eval", "--monte-carlo", "2", "--jobs", "-3"], "argument --jobs"),
    ("eval_mc_first_seed", ["eval", "--monte-carlo", "2", "--first-seed", "-5"], "argument --first-seed"),
    ("eval_mc_negative", ["eval", "--monte-carlo", "-1"], "argument --monte-carlo"),
    ("eval_grace_negative", ["eval", "set3", "--grace", "-1"], "argument --grace"),
    ("eval_grace_nan", ["eval", "set3", "--grace", "nan"], "argument --grace"),
    ("make_bags_out_under_file", ["make-bags", "--out", "AFILE/bags", "--sets", "3"], "--out"),
    ("make_bags_out_is_file", ["make-bags", "--out", "AFILE", "--sets", "3"], "a file of that name exists"),
    ("make_bags_sets9", ["make-bags", "--out", "TMP/b", "--sets", "9"], "argument --sets"),
    ("make_bags_seeds0", ["make-bags", "--out", "TMP/b", "--sets", "3", "--seeds", "0"], "argument --seeds"),
    ("calibrate_sets9", ["calibrate", "--sets", "9", "--out", "TMP/c.yaml"], "argument --sets"),
    ("calibrate_out_unwritable", ["calibrate", "--sets", "3", "--out", "AFILE/c.yaml"], "--out: cannot write"),
    ("calibrate_margin_negative", ["calibrate", "--margin", "-5", "--out", "TMP/c.yaml"], "argument --margin"),
    ("calibrate_nis_gate_negative", ["calibrate", "--rule", "rebase", "--nis-gate", "-1",
                                     "--out", "TMP/c.yaml"], "argument --nis-gate"),
    ("calibrate_faulty_bag", ["calibrate", "--bags", "set3", "--out", "TMP/c.yaml"],
     "ground truth shows faults"),
    ("unknown_preset", ["eval", "set3", "--estimator", "no_such_preset"], "'no_such_preset'"),
]


@pytest.mark.parametrize("argv, needle", [c[1:] for c in OFFLINE], ids=[c[0] for c in OFFLINE])
def test_offline_bad_arguments_are_one_line(tmp_path, afile, capsys, argv, needle):
    sub = {"AFILE": str(afile), "TMP": str(tmp_path)}

    def s(x):
        for k, v in sub.items():
            x = x.replace(k, v)
        return x
    rc, _out, err = _cli(capsys, [s(a) for a in argv])
    _one_line_error(rc, err, s(needle))
    assert not (tmp_path / "c.yaml").exists() and not (tmp_path / "b").exists()


def test_eval_binary_estimator_file(tmp_path, capsys):
    f = tmp_path / "garbage.yaml"
    f.write_bytes(bytes(range(256)) * 3)
    rc, _, err = _cli(capsys, ["eval", "set3", "--estimator", str(f)])
    _one_line_error(rc, err, "not a text (UTF-8) YAML file")


@pytest.mark.parametrize("alpha", [0.0, -1.0])
def test_eval_estimator_file_with_bad_alpha(tmp_path, capsys, alpha):
    f = _est_file(tmp_path / "est.yaml", alpha=alpha)
    rc, _, err = _cli(capsys, ["eval", "set3", "--estimator", f])
    _one_line_error(rc, err, f"plant.alpha: must be > 0, got {alpha}")


def test_eval_detector_param_not_estimated(tmp_path, capsys):
    doc = yaml.safe_load((ROOT / "config/detector_ekf_nl.yaml").read_text())
    doc["/**/detector"]["ros__parameters"]["actuator_current"]["param"] = "f_zzz"
    d = tmp_path / "det.yaml"
    d.write_text(yaml.safe_dump(doc))
    rc, _, err = _cli(capsys, ["eval", "set3", "--detector", str(d)])
    _one_line_error(rc, err, "actuator_current.param: 'f_zzz' is not an estimated parameter")


def test_misspelt_section_warns(tmp_path, capsys):
    doc = yaml.safe_load((ROOT / "config/ekf_nl.yaml").read_text())
    doc["/**/estimatr"] = {"ros__parameters": {"substeps": 4}}
    f = tmp_path / "est.yaml"
    f.write_text(yaml.safe_dump(doc))
    rc, out, err = _cli(capsys, ["eval", "set3", "--estimator", str(f)])
    lines = _lines(err)
    assert rc == 0 and len(lines) == 1 and "Traceback" not in err, err
    assert "'/**/estimatr'" in lines[0] and "warning" in lines[0] and "misspelt" in lines[0]
    assert "set3:" in out


def test_calibrate_nis_gate_without_rebase_warns(tmp_path, capsys):
    out_yaml = tmp_path / "c.yaml"
    rc, out, err = _cli(capsys, ["calibrate", "--sets", "3", "--seeds", "1", "--variants", "0",
                                 "--nis-gate", "3", "--out", str(out_yaml)])
    lines = _lines(err)
    assert rc == 0 and len(lines) == 1 and "--nis-gate is ignored" in lines[0], err
    assert out_yaml.exists()


@pytest.mark.parametrize("preset,factor", [("ekf_l", 15.0), ("ekf_nl", None)])
def test_calibrate_marks_the_rigid_model_ambiguous(tmp_path, capsys, preset, factor):
    """With the default template, a rigid embedded model (EKF-L) gets ``ambiguous_load`` =
    N·Kq on the current rule; a compliant one (EKF-NL) does not."""
    out_yaml = tmp_path / "c.yaml"
    rc, out, err = _cli(capsys, ["calibrate", "--estimator", preset, "--sets", "1", "--seeds", "1",
                                 "--variants", "0", "--out", str(out_yaml)])
    assert rc == 0, err
    sec = yaml.safe_load(out_yaml.read_text())["/**/detector"]["ros__parameters"]["actuator_current"]
    assert sec.get("ambiguous_load") == factor
    assert ("cannot tell a load from this fault" in out) == (factor is not None)


def test_calibrate_default_output_is_not_the_repository_config(tmp_path, capsys, monkeypatch):
    shipped = (ROOT / "config/detector_ekf_nl.yaml").read_bytes()
    monkeypatch.chdir(tmp_path)
    rc, out, err = _cli(capsys, ["calibrate", "--sets", "3", "--seeds", "1", "--variants", "0"])
    assert rc == 0, err
    assert (tmp_path / "detector_ekf_nl.yaml").exists() and "wrote detector_ekf_nl.yaml" in out
    assert (ROOT / "config/detector_ekf_nl.yaml").read_bytes() == shipped
    # a second run does not silently replace the first one's file
    rc, _, err = _cli(capsys, ["calibrate", "--sets", "3", "--seeds", "1", "--variants", "0"])
    _one_line_error(rc, err, "exists in the working directory")


def _bag_without_truth(src: Path, dst: Path) -> Path:
    from rosbags.rosbag2 import Reader, Writer, StoragePlugin
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    keep = ("/actuator/joint_states", "/actuator/speed_command")
    with Reader(src) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for c in r.connections:
            if c.topic in keep:
                conns[c.id] = w.add_connection(c.topic, c.msgtype, typestore=ts)
        for c, t, raw in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, raw)
    return dst


def test_eval_bag_without_ground_truth_reports_alarms_only(tmp_path, capsys):
    bag = _bag_without_truth(ROOT / "bags/set3", tmp_path / "notruth")
    js = tmp_path / "r.json"
    rc, out, err = _cli(capsys, ["eval", str(bag), "--json", str(js)])
    lines = _lines(err)
    assert rc == 0 and len(lines) == 1 and "cannot be scored" in lines[0], err
    assert "false-alarm" not in out and "absent" not in out and "alarms only" in out
    r = json.loads(js.read_text())["bags"][str(bag)]
    assert r["scored"] is False and set(r["faults"]) == {"actuator_current", "position_sensor"}
    # the set 3 faults are still found: alarms (not scores) are reported
    assert r["faults"]["position_sensor"]["alarms"]


def test_missing_rosbags_is_one_line(tmp_path):
    code = ("import sys\n"
            "for m in [k for k in sys.modules if k.startswith('rosbags')] + ['rosbags']:\n"
            "    sys.modules[m] = None\n"
            "from fdi_ros.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    p = subprocess.run([sys.executable, "-c", code, "eval", "set3"], env=dict(os.environ),
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    _one_line_error(p.returncode, p.stderr, "'rosbags' is not installed")


# ----------------------------------------------------------------------------- nodes
def _node(args, env, timeout=60, pre=""):
    cmd = [sys.executable, "-m", "fdi_ros.cli", *args]
    if pre:   # run the cli with a prologue (hide a package) instead of -m
        code = pre + "from fdi_ros.cli import main\nsys.exit(main(sys.argv[1:]))\n"
        cmd = [sys.executable, "-c", code, *args]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


def _lying_bags(tmp_path) -> dict:
    """Copies of set3 whose metadata.yaml lies: the joint_states topic renamed, its message
    count doubled, or the topic left out."""
    out = {}
    for kind in ("renamed", "count", "omitted"):
        d = tmp_path / f"lie_{kind}"
        shutil.copytree(ROOT / "bags/set3", d)
        meta = yaml.safe_load((d / "metadata.yaml").read_text())
        info = meta["rosbag2_bagfile_information"]
        tw = info["topics_with_message_count"]
        js = [x for x in tw if x["topic_metadata"]["name"] == "/actuator/joint_states"][0]
        if kind == "renamed":
            js["topic_metadata"]["name"] = "/actuator/joint_statez"
        elif kind == "count":
            js["message_count"] *= 2
        else:
            tw.remove(js)
        (d / "metadata.yaml").write_text(yaml.safe_dump(meta))
        out[kind] = d
    return out


NODE_CASES = [
    ("alpha_zero", ["estimator", "--ros-args", "-p", "plant.alpha:=0.0"], "plant.alpha: must be > 0"),
    ("alpha_negative", ["estimator", "--ros-args", "-p", "plant.alpha:=-1.0"], "plant.alpha: must be > 0"),
    ("bad_measurement_topic", ["estimator", "--ros-args", "-p", "measurement_topic:=bad topic!"],
     "parameter 'measurement_topic': invalid topic name 'bad topic!'"),
    ("bad_topic_pair", ["pair", "--ros-args", "-p", "command_topic:=1x"],
     "parameter 'command_topic': invalid topic name '1x'"),
    ("bad_detector_topic", ["detector", "--ros-args", "-p", "estimate_topic:=a//b"],
     "parameter 'estimate_topic': invalid topic name 'a//b'"),
    ("unknown_preset_with_partial_values", ["estimator", "--ros-args", "-p", "preset:=nope",
                                            "-p", "model:=soft"], "preset 'nope': no config named 'nope'"),
]


@pytest.mark.parametrize("args, needle", [c[1:] for c in NODE_CASES], ids=[c[0] for c in NODE_CASES])
def test_node_bad_parameters_are_one_line(ros_env, args, needle):
    pytest.importorskip("rclpy")
    p = _node(args, ros_env)
    _one_line_error(p.returncode, p.stderr, needle)


def test_replay_refuses_lying_metadata(ros_env, tmp_path):
    pytest.importorskip("rclpy")
    for kind, bag in _lying_bags(tmp_path).items():
        p = _node(["replay", "--ros-args", "-p", f"bag:={bag}", "-p", "rate:=50.0"], ros_env)
        line = _one_line_error(p.returncode, p.stderr, "metadata.yaml does not match the storage")
        assert "/actuator/joint_states" in line, (kind, line)
    # the unedited copy replays (exit 0): the check does not refuse honest bags
    p = _node(["replay", "--ros-args", "-p", f"bag:={ROOT / 'bags/set3'}", "-p", "rate:=50.0",
               "-p", "progress_period:=0.0"], ros_env)
    assert p.returncode == 0 and "replay finished: 901 messages" in p.stderr, p.stderr


def test_replay_without_rosbags_is_one_line(ros_env):
    pytest.importorskip("rclpy")
    pre = ("import sys\nfor m in [k for k in sys.modules if k.startswith('rosbags')] + "
           "['rosbags', 'rosbags.highlevel']:\n    sys.modules[m] = None\n")
    p = _node(["replay", "--ros-args", "-p", "bag:=set3"], ros_env, pre=pre)
    _one_line_error(p.returncode, p.stderr, "'rosbags' is not installed")


def test_node_warns_about_misspelt_section(ros_env, tmp_path):
    pytest.importorskip("rclpy")
    from fdi_ros.nodes.harness import NodeProcess

    f = tmp_path / "p.yaml"
    f.write_text(yaml.safe_dump({"/**/estimatr": {"ros__parameters": {"substeps": 4}}}))
    with NodeProcess("estimator", ["--params-file", str(f)], log_dir=tmp_path) as proc:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "preset ekf_nl" not in proc.output():
            assert proc.poll() is None, proc.output()
            time.sleep(0.1)
        out = proc.output()
    assert "section(s) ['/**/estimatr'] name no fdi_ros node" in out, out
    assert "Traceback" not in out


# ----------------------------------------------------------------------------- MCAP export
def test_eval_mcap_export_reads_back(tmp_path, capsys):
    """``fdi eval --mcap``: ros2 profile, ros2msg schemas, CDR; every accepted sample's
    estimate (means, σ, NIS) and detector levels read back equal to the offline run."""
    import numpy as np
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    from fdi_ros.bagio.actuator_bag import read_actuator_bag
    from fdi_ros.evaluation.runner import run
    from fdi_ros.tools.common import load_estimator, load_rules

    out = tmp_path / "run.mcap"
    rc, stdout, err = _cli(capsys, ["eval", "set3", "--mcap", str(out)])
    assert rc == 0 and f"wrote {out}" in stdout, err
    data = read_actuator_bag(ROOT / "bags/set3")
    rr = run(data, load_estimator("ekf_nl"), load_rules("detector_ekf_nl"))
    ts = get_typestore(Stores.ROS2_JAZZY)
    est, diag = [], []
    with open(out, "rb") as fh:
        r = make_reader(fh)
        assert r.get_header().profile == "ros2"
        for schema, channel, m in r.iter_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            msg = ts.deserialize_cdr(m.data, schema.name)
            (est if channel.topic == "/fdi/estimate" else diag).append((m.log_time, msg))
    keep = ~rr.rejected
    assert len(est) == len(diag) == int(keep.sum()) == 300
    stamps = data.t0_ns + np.round(rr.t[keep] * 1e9).astype(np.int64)
    assert [t for t, _ in est] == stamps.tolist()
    assert list(est[0][1].name) == list(rr.names)
    np.testing.assert_array_equal(np.array([m.position for _, m in est]), rr.z[keep])
    np.testing.assert_array_equal(np.array([m.velocity for _, m in est]), rr.sigma[keep])
    np.testing.assert_array_equal(np.array([m.effort[0] for _, m in est]), rr.nis[keep])
    for f, label in (("actuator_current", "actuator current"), ("position_sensor", "position sensor")):
        lv = [[s.level for s in m.status if s.name == f"detector: {label}"][0] for _, m in diag]
        assert lv == rr.level[f][keep].tolist()
        assert max(lv) == 2            # the set 3 faults are in the file as ERROR


def test_eval_mcap_needs_one_bag_and_a_writable_path(tmp_path, afile, capsys):
    rc, _, err = _cli(capsys, ["eval", "set3", "set4", "--mcap", str(tmp_path / "x.mcap")])
    _one_line_error(rc, err, "--mcap writes the run of one bag")
    rc, _, err = _cli(capsys, ["eval", "set3", "--mcap", str(afile / "x.mcap")])
    _one_line_error(rc, err, "cannot write")
