"""N actuator monitors in one object: per actuator a ``ParameterEKF`` and a ``Detector``.

:func:`specs_from_params` turns flat (ROS-style, dotted) parameters into one
:class:`ActuatorSpec` per name in ``actuators``: which joints give the motor speed n_m
(``<name>.motor_joint``, its velocity) and the servo position s_m (``<name>.servo_joint``,
its position), the JointState topic they come on (``<name>.joint_states_topic``, empty: the
node's), where the speed command n_ref comes from (``<name>.command.*``,
:mod:`.commands`), the estimator preset and overrides (``<name>.preset``,
``<name>.estimator.*``: the keys of an estimator YAML) and the detector thresholds
(``<name>.detector_preset``, ``<name>.detector.*``: the keys of a detector YAML), each
defaulting to the shipped presets. Every error names the parameter.

:class:`Fleet` owns the N (filter, detector) pairs and steps them for one measurement
message: :meth:`Fleet.measurements` reads ``y = [n_m, s_m/α]`` of every actuator from the
message (:class:`~.jointmap.JointMap`), :meth:`Fleet.step` runs the filters and the
detectors. Per actuator it does exactly what the offline evaluation
(``fdi_ros.evaluation.runner.run``) does per sample: the filter time counts from the first
measurement, a missing or non-finite command is replaced by the last valid one (held), a
sample without any command or with an unusable measurement is rejected (the filter
untouched) and a decision is made for every accepted sample, so each actuator's estimates
and levels equal the offline run on its own data bit for bit. A time step above the
preset's ``max_gap`` restarts that actuator's filter and detector on the new sample.
ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .commands import CommandConfigError, CommandSet, command_source
from .jointmap import JointMap

DEFAULT_PRESET = "ekf_nl"
DEFAULT_ACTUATOR = "actuator"
#: the defaults of the fleet node's topic parameters (the bag interface's topics), shared
#: by the node and by the bag reader of fdi_ros.identification.topics
TOPIC_DEFAULTS = {"joint_states_topic": "actuator/joint_states",
                  "command_topic": "actuator/speed_command",
                  "command_array_topic": "commands"}
#: the keys an actuator section may have (``estimator.*`` and ``detector.*`` are maps)
ACTUATOR_KEYS = ("motor_joint", "servo_joint", "command", "hardware_id", "preset",
                 "estimator", "detector_preset", "detector", "joint_states_topic")

OK, WARN, ERROR, STALE = 0, 1, 2, 3


class FleetConfigError(ValueError):
    """The fleet's parameters are wrong; the message names the parameter and the reason."""


@dataclass
class ActuatorSpec:
    name: str
    motor_joint: str
    servo_joint: str
    command: object                 # JointStateCommand | ArrayCommand
    hardware_id: str
    config: object                  # EKFConfig
    detector_params: dict           # merged detector parameters (flat)
    preset: str = DEFAULT_PRESET
    detector_preset: str = ""
    joint_states_topic: str = ""    # "": the node's joint_states_topic

    def make(self):
        """A fresh (ParameterEKF, detector) pair of this actuator."""
        from ..detection.joint import detector_from_dict
        from ..estimation.ekf import ParameterEKF

        return ParameterEKF(self.config), detector_from_dict(dict(self.detector_params))


def _nest(params: dict) -> dict:
    out: dict = {}
    for k, v in params.items():
        head, _, tail = k.partition(".")
        if tail:
            sub = out.setdefault(head, {})
            if not isinstance(sub, dict):
                raise FleetConfigError(f"parameter '{head}': cannot be both a value and a map "
                                       f"(also given: '{k}')")
            sub[tail] = v
        else:
            if isinstance(out.get(head), dict):
                raise FleetConfigError(f"parameter '{head}': cannot be both a value and a map")
            out[head] = v
    return out


def _flat_under(d: dict, prefix: str) -> dict:
    """Keys of the flat map ``d`` under ``prefix.`` with the prefix removed."""
    n = len(prefix) + 1
    return {k[n:]: v for k, v in d.items() if k.startswith(prefix + ".")}


def _name(v, what):
    if not isinstance(v, str) or not v:
        raise FleetConfigError(f"parameter '{what}': expected a non-empty string, got {v!r}")
    return v


def _estimator_config(name: str, preset: str, overrides: dict):
    from ..estimation.config import ConfigError, EKFConfig
    from ..paramfile import ParamFileError, config_path, load_params

    try:
        merged = load_params(config_path(preset), "estimator")
    except FileNotFoundError:
        if not overrides:
            raise FleetConfigError(f"parameter '{name}.preset': no estimator parameter file named "
                                   f"{preset!r} (a file in config/, e.g. ekf_nl)") from None
        merged = {}
    except ParamFileError as e:
        raise FleetConfigError(f"parameter '{name}.preset': {e}") from None
    merged.update(overrides)
    merged["preset"] = preset
    try:
        cfg = EKFConfig.from_dict(merged)
    except ConfigError as e:
        raise FleetConfigError(f"parameter '{name}.estimator': {e}") from None
    if cfg.model == "rotor":
        raise FleetConfigError(f"parameter '{name}.preset': {preset!r} is a rotor preset; the fleet "
                               f"monitors actuators (motor speed + servo position)")
    return cfg


def _detector_params(name: str, det_preset: str, est_preset: str, overrides: dict):
    from ..detection.detector import DetectorConfigError
    from ..detection.joint import detector_from_dict
    from ..paramfile import ParamFileError, config_path, load_params

    if not det_preset:
        det_preset = f"detector_{est_preset}"
        try:
            config_path(det_preset)
        except FileNotFoundError:
            det_preset = f"detector_{DEFAULT_PRESET}"
    try:
        merged = load_params(config_path(det_preset), "detector")
    except FileNotFoundError:
        raise FleetConfigError(f"parameter '{name}.detector_preset': no detector parameter file "
                               f"named {det_preset!r} (a file in config/, e.g. detector_ekf_nl)") from None
    except ParamFileError as e:
        raise FleetConfigError(f"parameter '{name}.detector_preset': {e}") from None
    merged.update(overrides)
    try:
        detector_from_dict(dict(merged))
    except DetectorConfigError as e:
        raise FleetConfigError(f"parameter '{name}.detector': {e}") from None
    return merged, det_preset


def specs_from_params(params: dict) -> list:
    """One :class:`ActuatorSpec` per name in ``params['actuators']`` (default: one actuator
    named ``actuator`` on the shipped bags' joints ``motor``/``servo``). ``params`` is flat
    (dotted) or nested; top-level ``preset`` and ``detector_preset`` are the defaults of
    every actuator. FleetConfigError names the wrong parameter."""
    flat = {}
    for k, v in params.items():
        if isinstance(v, dict):
            from ..paramfile import _flatten
            flat.update({f"{k}.{kk}": vv for kk, vv in _flatten(v).items()})
        else:
            flat[k] = v
    names = flat.get("actuators", [DEFAULT_ACTUATOR])
    if isinstance(names, str) or not isinstance(names, (list, tuple)) or not names:
        raise FleetConfigError(f"parameter 'actuators': expected a non-empty list of actuator "
                               f"names, got {names!r}")
    for a in names:
        if not isinstance(a, str) or not a or "." in a or a in ("actuators", "preset",
                                                                "detector_preset"):
            raise FleetConfigError(f"parameter 'actuators': {a!r} is not a usable actuator name "
                                   f"(a non-empty string without '.')")
    if len(set(names)) != len(names):
        dup = sorted({a for a in names if names.count(a) > 1})
        raise FleetConfigError(f"parameter 'actuators': names repeated: {dup}")
    default_preset = _name(flat.get("preset", DEFAULT_PRESET), "preset")
    default_det = flat.get("detector_preset", "")
    if not isinstance(default_det, str):
        raise FleetConfigError(f"parameter 'detector_preset': expected a detector file name, "
                               f"got {default_det!r}")
    stray = sorted(k for k in flat if "." in k and k.split(".", 1)[0] not in names)
    if stray:
        raise FleetConfigError(f"parameter '{stray[0]}': '{stray[0].split('.', 1)[0]}' is not in "
                               f"actuators {list(names)}")
    single = names == [DEFAULT_ACTUATOR] or list(names) == [DEFAULT_ACTUATOR]
    specs = []
    seen_hw = {}
    for a in names:
        sec = _flat_under(flat, a)
        unknown = sorted({k.split(".", 1)[0] for k in sec} - set(ACTUATOR_KEYS))
        if unknown:
            raise FleetConfigError(f"parameter '{a}.{unknown[0]}': unknown actuator setting (known: "
                                   f"{', '.join(ACTUATOR_KEYS)})")
        motor = _name(sec.get("motor_joint", "motor"), f"{a}.motor_joint")
        servo = _name(sec.get("servo_joint", "servo"), f"{a}.servo_joint")
        try:
            cmd = command_source(a, _flat_under(sec, "command"), motor)
        except CommandConfigError as e:
            key, _, why = str(e).partition(": ")
            raise FleetConfigError(f"parameter '{key}': {why}") from None
        hw = _name(sec.get("hardware_id", "industrial_actuator" if single else a), f"{a}.hardware_id")
        if hw in seen_hw:
            raise FleetConfigError(f"parameter '{a}.hardware_id': {hw!r} is also {seen_hw[hw]}'s; "
                                   f"dashboards key statuses by hardware_id")
        seen_hw[hw] = a
        preset = _name(sec.get("preset", default_preset), f"{a}.preset")
        cfg = _estimator_config(a, preset, _flat_under(sec, "estimator"))
        det_preset = sec.get("detector_preset", default_det)
        if not isinstance(det_preset, str):
            raise FleetConfigError(f"parameter '{a}.detector_preset': expected a detector file "
                                   f"name, got {det_preset!r}")
        det_params, det_preset = _detector_params(a, det_preset, preset, _flat_under(sec, "detector"))
        topic = sec.get("joint_states_topic", "")
        if not isinstance(topic, str):
            raise FleetConfigError(f"parameter '{a}.joint_states_topic': expected a topic name "
                                   f"(empty: the node's joint_states_topic), got {topic!r}")
        specs.append(ActuatorSpec(a, motor, servo, cmd, hw, cfg, det_params, preset, det_preset,
                                  topic))
    return specs


def topic_groups(specs, default_topic: str) -> list:
    """The actuators by JointState topic: ``[(topic, [spec, …])]``, topics in the order of
    their first actuator, each actuator's ``joint_states_topic`` or ``default_topic``. Each
    group is one measurement stream: its own :class:`Fleet`, pairing and loss accounting."""
    groups: dict = {}
    for s in specs:
        groups.setdefault(s.joint_states_topic or default_topic, []).append(s)
    return list(groups.items())


@dataclass
class Outcome:
    """One actuator's result for one measurement: accepted (``statuses`` one per fault,
    ``result`` the filter's StepResult) or rejected (``problem`` says why, ``level`` WARN
    or ERROR). ``held``: the command was the last valid one, not the sample's own."""

    index: int
    t: float                        # filter time [s] (NaN when rejected before a time existed)
    statuses: list | None
    result: object | None
    problem: str = ""
    level: int = OK
    held: bool = False


@dataclass
class _Actuator:
    spec: ActuatorSpec
    ekf: object
    det: object
    alpha: float
    epoch_ns: int | None = None
    u_last: float | None = None
    counts: dict = field(default_factory=lambda: dict(processed=0, rejected=0, commands_held=0,
                                                     no_command=0, restarts=0))
    last_problem: str = ""
    u_before: float | None = None   # the held command before the current step
    u_prov: float | None = None     # the provisional command the current step stored
    stepped: bool = False           # the current step was accepted by the filter


class Fleet:
    """The N monitors of a list of :class:`ActuatorSpec` and their joint/command maps."""

    def __init__(self, specs):
        if not specs:
            raise FleetConfigError("parameter 'actuators': no actuator to monitor")
        self.specs = list(specs)
        self.units = []
        for s in self.specs:
            ekf, det = s.make()
            # the actuator's second output is the position divided by the sensor scale α
            # (the same α as the offline evaluation's measurement_arrays)
            alpha = float(s.config.plant.get("alpha", 0.978))
            self.units.append(_Actuator(s, ekf, det, alpha))
        self.n = len(self.units)
        wanted = []
        for s in self.specs:
            wanted += [("velocity", s.motor_joint), ("position", s.servo_joint)]
        self.jmap = JointMap(wanted)
        self.commands = CommandSet([s.command for s in self.specs])
        self.alpha = np.array([u.alpha for u in self.units])
        from ..estimation.ekf import RejectedSample, TimeGap
        self._errors = (RejectedSample, TimeGap)

    def reset(self, epoch_ns: int | None = None) -> None:
        """Every filter and detector restarts (a new timeline from ``epoch_ns``, a reset)."""
        for u in self.units:
            u.ekf.reset()
            u.det.reset()
            u.epoch_ns = epoch_ns
            u.u_last = u.u_before = u.u_prov = None
            u.stepped = False

    def measurements(self, msg):
        """(Y (N, 2) = [n_m, s_m/α] per actuator, NaN where unusable; reasons (N,): None or
        why the actuator's measurement is unusable)."""
        v, why = self.jmap.extract(msg)
        Y = v.reshape(self.n, 2)             # extract's array is new: no copy needed
        Y[:, 1] /= self.alpha
        if not any(why):
            return Y, [None] * self.n
        return Y, [why[2 * k] or why[2 * k + 1] for k in range(self.n)]

    def step(self, t_ns: int, Y, ywhy, U, uwhy):
        """Step every actuator with its row of ``Y`` and its (provisional) command ``U[k]``
        (NaN: hold the last valid one; ``uwhy[k]`` the reason it is missing); returns N
        :class:`Outcome`. The command only matters from the next step on (the prediction
        over (t_{k-1}, t_k] uses the one stored at t_{k-1}); :meth:`finalize` replaces it
        once the command of t_k is final, so the filters end up exactly as offline."""
        RejectedSample, TimeGap = self._errors
        out = []
        Ul = U.tolist()
        for k, a in enumerate(self.units):
            if a.epoch_ns is None:          # the filter time counts from the first measurement
                a.epoch_ns = t_ns
            c = a.counts
            a.stepped = False
            a.u_before = a.u_last
            u = Ul[k]
            held = False
            if not math.isfinite(u):         # a missing command: the last valid one is held
                if a.u_last is None:
                    c["no_command"] += 1
                    c["rejected"] += 1
                    a.last_problem = uwhy[k] or "no valid speed command yet"
                    a.u_prov = None
                    out.append(Outcome(k, math.nan, None, None, a.last_problem, WARN))
                    continue
                u = a.u_last
                held = True
                c["commands_held"] += 1
            a.u_last = a.u_prov = u
            why = ywhy[k]
            if why is not None:
                c["rejected"] += 1
                a.last_problem = why
                # a joint that is not there or a malformed message will not fix itself
                lvl = ERROR if (why.startswith("no joint") or " values for " in why) else WARN
                out.append(Outcome(k, math.nan, None, None, why, lvl, held))
                continue
            t = (t_ns - a.epoch_ns) / 1e9
            try:
                r = a.ekf.step(t, Y[k], np.array([u]))
            except TimeGap as e:
                # restart this actuator's filter and detector on the new sample
                a.ekf.reset()
                a.det.reset()
                a.epoch_ns = t_ns
                c["restarts"] += 1
                a.last_problem = f"{e}: filter restarted"
                t = 0.0
                try:
                    r = a.ekf.step(t, Y[k], np.array([u]))
                except RejectedSample as e2:
                    c["rejected"] += 1
                    a.last_problem = str(e2)
                    out.append(Outcome(k, t, None, None, str(e2), WARN, held))
                    continue
            except RejectedSample as e:
                c["rejected"] += 1
                a.last_problem = str(e)
                out.append(Outcome(k, t, None, None, str(e), WARN, held))
                continue
            a.stepped = True
            if r.reset:
                a.det.reset()
            c["processed"] += 1
            est = dict(zip(r.names, zip(r.z.tolist(), r.sigma.tolist())))
            out.append(Outcome(k, t, a.det.step(t, est, r.nis), r, "", OK, held))
        return out

    def finalize(self, U) -> None:
        """The commands of the last step are final (``U``, NaN where missing): each
        actuator's held command becomes the final one, and a filter that stored a different
        provisional command gets the final one (``ParameterEKF.set_input``)."""
        from ..estimation.ekf import RejectedSample

        for k, u in enumerate(U.tolist()):
            a = self.units[k]
            if not math.isfinite(u):
                u = a.u_before
                if u is None:
                    continue
            a.u_last = u
            if a.stepped and u != a.u_prov:
                try:
                    a.ekf.set_input(np.array([u]))
                except RejectedSample as e:       # pragma: no cover (u is finite)
                    a.last_problem = f"final command not usable ({e}): the provisional one is kept"
