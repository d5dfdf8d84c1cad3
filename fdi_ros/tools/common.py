"""Shared helpers of the offline tools: load estimator/detector YAML, make scenario batches."""
from __future__ import annotations

import sys

from ..detection.detector import rules_from_params
from ..estimation.config import EKFConfig
from ..paramfile import config_path, load_params


def load_estimator(name_or_path: str) -> EKFConfig:
    """An estimator preset by name (``ekf_nl``) or a YAML path; section ``estimator``."""
    return EKFConfig.from_dict(load_params(config_path(name_or_path), "estimator"))


def load_rules(name_or_path: str):
    return rules_from_params(load_params(config_path(name_or_path), "detector"))


def fail(prog: str, msg: str, code: int = 2) -> int:
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return code
