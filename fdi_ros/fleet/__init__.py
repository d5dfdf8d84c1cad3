"""Many actuators in one process, from a robot's standard topics (ROS-free core).

A robot publishes all its joints in one ``sensor_msgs/JointState`` (names in any order,
any number of joints) and takes speed commands either as a JointState or as a
``std_msgs/Float64MultiArray`` (ros2_control's forward command controllers). This package
maps such streams onto N actuator monitors, each the pair ``ParameterEKF`` + ``Detector``
the single-actuator nodes run, so that one process watches a whole arm:

- :mod:`.jointmap`: joint names → indices, re-resolved when the name order changes, with
  the reason when a joint is missing or a message is malformed;
- :mod:`.commands`: where an actuator's speed command n_ref comes from (a JointState
  velocity by joint name, or an index in a Float64MultiArray);
- :mod:`.stream`: the messages in, paired by the project's ``fdi_ros.pairing.StreamPairer``
  (the same pairing as the single-actuator estimator and the offline reader);
- :mod:`.monitor`: the actuator specifications (from flat ROS-style parameters) and the
  :class:`~.monitor.Fleet` that steps N filters and detectors per sample;
- :mod:`.status`: the statuses' names, every sample's ``fdi/status`` bytes and the
  ``/diagnostics`` statuses, published the diagnostic_updater way by
  :class:`fdi_ros.status_throttle.StatusThrottle` (the detector node's rule).

The node ``fdi_ros.nodes.fleet`` is a thin adapter around it (docs/FLEET.md).
"""
