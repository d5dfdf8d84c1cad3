"""Plant models behind one interface (:class:`~fdi_ros.models.base.StateSpaceModel`).

``build_model(kind, plant)`` is the registry the estimator configuration uses: it maps a
model name from a YAML file (``linear``, ``soft``, ``complex``; the rotor registers
``rotor``) and a dict of physical parameters to a model object.
"""
from __future__ import annotations

from typing import Callable

_REGISTRY: dict[str, Callable] = {}


def register(kind: str, factory: Callable) -> None:
    """Register ``factory(plant: dict | None) -> StateSpaceModel`` under ``kind``."""
    _REGISTRY[kind] = factory


def _actuator(kind):
    def make(plant=None):
        from .actuator import ActuatorParams, make_model
        return make_model(kind, ActuatorParams.from_dict(plant))
    return make


for _k in ("linear", "soft", "complex"):
    register(_k, _actuator(_k))


def _rotor(plant=None):
    from . import rotor  # noqa: F401  (the rotor module provides build_from_dict)
    return rotor.build_from_dict(plant)


register("rotor", _rotor)


def model_kinds() -> list[str]:
    return sorted(_REGISTRY)


def build_model(kind: str, plant: dict | None = None):
    if kind not in _REGISTRY:
        raise ValueError(f"unknown model {kind!r}; choose one of {model_kinds()}")
    return _REGISTRY[kind](plant)
