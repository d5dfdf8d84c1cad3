"""Packaging for fdi_ros: an ament_python package that also installs with pip.

colcon (ament_python) puts the console scripts into lib/fdi_ros/ (see setup.cfg) and the
data files into share/; pip puts the scripts into the venv's bin/. Configs are shipped both
as data files (for ``ros2 run`` / ament_index) and as package data (for the pip venv).
"""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = "fdi_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ] + [
        # one bag per directory; a collection (bags/example_actuator/) holds bag directories
        ("share/" + package_name + "/" + d, [f for f in glob(d + "/*") if os.path.isfile(f)])
        for d in sorted(glob("bags/*") + glob("bags/*/*"))
        if os.path.isdir(d) and any(os.path.isfile(f) for f in glob(d + "/*"))
    ],
    install_requires=[
        "ros-jazzy-rclpy",
        "ros-jazzy-common-interfaces",
        "ros-jazzy-rmw-fastrtps-cpp",
        "numpy",
        "scipy",
        "rosbags",
        "mcap",
        "pyyaml",
        "matplotlib",
        "tqdm",
    ],
    extras_require={
        # numba: the compiled EKF fast path (backend: numba|auto); tests check it equals numpy
        "test": ["pytest", "pytest-timeout", "hypothesis", "numba", "filterpy", "dask[distributed]"],
        "fast": ["numba"],
        "bench": ["filterpy", "numba"],
        # fdi calibrate / fdi eval --scheduler ADDRESS: run on a dask.distributed cluster
        "dask": ["dask[distributed]"],
    },
    zip_safe=True,
    maintainer="fdi_ros developers",
    maintainer_email="dev@fdi-ros.local",
    description="Fault detection and isolation by EKF parameter estimation, as ROS 2 nodes",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "fdi = fdi_ros.cli:main",
            "replay = fdi_ros.nodes.replay:main",
            "estimator = fdi_ros.nodes.estimator:main",
            "detector = fdi_ros.nodes.detector:main",
            "pair = fdi_ros.nodes.pair:main",
            "fleet = fdi_ros.nodes.fleet:main",
        ],
    },
)
