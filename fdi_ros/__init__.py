"""fdi_ros: fault detection and isolation by EKF parameter estimation.

The core (``models``, ``sim``, ``estimation``, ``detection``, ``bagio``, ``evaluation``)
imports no ROS; ``nodes`` holds the thin rclpy adapters.

Importing the package limits BLAS/OpenMP to one thread unless the user set the variables:
the filters multiply 5×5…48×48 matrices, for which a multi-threaded OpenBLAS only adds
synchronisation, which on a loaded machine makes a small ``expm`` many times slower
(docs/PERFORMANCE.md). It must happen before numpy is first imported, hence here.
"""
import os as _os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
