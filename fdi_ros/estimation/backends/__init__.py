"""Estimator backends: the arithmetic of :class:`~fdi_ros.estimation.ekf.ParameterEKF`.

``EKFConfig.backend`` picks one (:func:`select`): ``numpy`` — :class:`.numpy_backend.NumpyBackend`
for any model (the reference); ``numba`` — the compiled backend of the model
(:class:`.actuator_numba.ActuatorNumba` for the linear and soft actuators,
:class:`.rotor_numba.RotorNumba` for the rotor), an error when numba or a compiled backend
for the model is missing; ``auto`` — the compiled one when it can be used, else NumPy. The
protocol a backend implements is :class:`.base.Backend`.
"""
from __future__ import annotations

from .base import Backend, FilterSpec, n_substeps, out_layout
from .numpy_backend import NumpyBackend

BACKENDS = ("numpy", "numba", "auto")


def select(spec: FilterSpec, backend: str | None = None) -> Backend:
    """The backend for ``spec`` per ``backend`` (default ``spec.config.backend``)."""
    from ...models.rotor import RotorModel
    from . import numba_kernels
    from .actuator_numba import model_kind

    backend = backend or getattr(spec.config, "backend", "numpy")
    if backend == "numpy":
        return NumpyBackend(spec)
    have = numba_kernels.available()
    if isinstance(spec.model, RotorModel):
        if backend == "auto" and not have:
            return NumpyBackend(spec)
        from .rotor_numba import RotorNumba
        return RotorNumba(spec)
    if model_kind(spec.model) is None or not have:
        if backend == "numba":
            why = "numba is not installed" if not have else \
                f"no compiled path for model {type(spec.model).__name__}"
            raise ValueError(f"backend: 'numba' requested but {why}")
        return NumpyBackend(spec)
    from .actuator_numba import ActuatorNumba
    return ActuatorNumba(spec)


__all__ = ["BACKENDS", "Backend", "FilterSpec", "NumpyBackend", "n_substeps", "out_layout", "select"]
