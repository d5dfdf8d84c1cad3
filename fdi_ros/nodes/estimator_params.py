"""The estimator node's parameters: defaults, checks, declaration, and the configs built from them.

One place for everything the node reads from ROS parameters (``declare_params``), so the
declaration can be swapped for a schema-driven one without touching the node. Node-level keys
are ``NODE_PARAMS``; every other parameter is the ``ros__parameters`` of an estimator YAML
(``config/ekf_*.yaml``), passed to :meth:`EKFConfig.from_dict` with the shipped file named by
``preset`` supplying defaults (``build_config``). ``pairing_config`` turns the node's pairing
keys and the filter's sample time T and ``max_gap`` into the StreamPairer's window.
"""
from __future__ import annotations

import math

from ._common import (PAIR_PARAMS, SCHED_PARAMS, StartupError, all_params, check_pair_params,
                      check_sched_params, declare)

PROG = "estimator"
DEFAULT_PRESET = "ekf_nl"

#: node-level parameters (everything else goes to EKFConfig.from_dict)
NODE_PARAMS = {
    "measurement_topic": "actuator/joint_states",
    "command_topic": "actuator/speed_command",
    "estimate_topic": "fdi/estimate",
    "diagnostics_topic": "/diagnostics",
    "hardware_id": "industrial_actuator",
    "qos_depth": 1000,
    # pairing window (docs/PAIRING.md): command stream silent this long -> the latest
    # earlier command is held; a stamp further back than time_jump_threshold is stale or a
    # new timeline; a command further ahead than command_lead waits for the measurements
    "pairing_timeout": 0.1,
    "time_jump_threshold": 0.5,
    "command_lead": 0.05,
    "diagnostics_period": 1.0,
    "stats_window": 100,
    # publish the states' means/σ in fdi/estimate (θ, innovations and NIS always); the
    # rotor adapter defaults to false: 44 states cost ~1 ms per message to encode
    "publish_states": True,
    # publish every k-th estimate (1: all). The filter still processes every sample; the
    # rotor adapter defaults to 4 (2 kHz bags: 500 estimates/s for the detector)
    "publish_every": 1,
    # per executor wake, take every message already queued on both subscriptions (one wake
    # per batch instead of one per message); the rotor adapter defaults to true
    "take_all": False,
    # publish fdi/estimate as CDR bytes written in Python (nodes.cdr) and read the
    # actuator's JointStates from their CDR bytes (adapters.parse_joint_state); false:
    # rclpy's typed messages
    "raw_cdr": True,
    # real-time set-up and spinning of the process (_common.SCHED_PARAMS)
    **SCHED_PARAMS,
    # the composed pair's intra-process handoff (_common.PAIR_PARAMS; ignored standalone)
    **PAIR_PARAMS,
}


def check_node_params(p: dict) -> None:
    """StartupError naming the first node-level parameter with a wrong type or range."""
    for k in ("measurement_topic", "command_topic", "estimate_topic", "diagnostics_topic",
              "hardware_id"):
        if not isinstance(p[k], str) or not p[k]:
            raise StartupError(f"parameter '{k}': expected a non-empty string, got {p[k]!r}")
    for k in ("publish_states", "take_all", "raw_cdr"):
        if not isinstance(p[k], bool):
            raise StartupError(f"parameter '{k}': expected true or false, got {p[k]!r}")
    for k in ("qos_depth", "stats_window", "publish_every"):
        v = p[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise StartupError(f"parameter '{k}': expected an integer >= 1, got {v!r}")
    for k in ("pairing_timeout", "time_jump_threshold", "command_lead", "diagnostics_period"):
        v = p[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise StartupError(f"parameter '{k}': expected a number > 0, got {v!r}")
        p[k] = float(v)
    check_sched_params(p)
    check_pair_params(p)


def declare_params(node) -> tuple:
    """Declare and check the node's parameters → (node-level dict, core dict)."""
    p = {k: declare(node, k, v) for k, v in NODE_PARAMS.items()}
    check_node_params(p)
    return p, all_params(node, exclude=NODE_PARAMS)


def build_config(params: dict):
    """EKFConfig from the node's parameters, the preset file's values as defaults."""
    from ..estimation.config import ConfigError, EKFConfig
    from ..paramfile import config_path
    from ._common import load_preset

    preset = params.get("preset", DEFAULT_PRESET)
    if not isinstance(preset, str) or not preset:
        raise StartupError(f"preset: expected a preset name such as 'ekf_nl', got {preset!r}")
    try:
        config_path(preset)
        have_file, missing = True, ""
    except FileNotFoundError as e:
        have_file, missing = False, str(e)
    if have_file:
        merged = load_preset(PROG, preset, "estimator")
    elif set(params) <= {"preset"}:
        raise StartupError(f"preset: no parameter file for preset {preset!r}; give one with "
                           f"--params-file or -p preset:=<name of a file in config/>")
    else:
        merged = {}
    merged.update(params)
    merged["preset"] = preset
    try:
        return EKFConfig.from_dict(merged)
    except ConfigError as e:
        if not have_file:   # the values were meant to come from a preset that does not exist
            raise StartupError(f"preset {preset!r}: {missing}; the parameters given do not "
                               f"make a whole estimator without it ({e})") from None
        raise StartupError(f"invalid estimator parameter: {e}") from None



def pairing_config(p: dict, config):
    """The StreamPairer window from the node's parameters and the filter's T and max_gap."""
    from ..pairing import PairingConfig

    try:
        return PairingConfig(sample_time=float(config.sample_time), max_gap=float(config.max_gap),
                             jump_threshold=p["time_jump_threshold"],
                             command_lead=p["command_lead"], pairing_timeout=p["pairing_timeout"],
                             max_pending=p["qos_depth"])
    except ValueError as e:
        raise StartupError(str(e)) from None
