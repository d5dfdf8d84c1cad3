"""Identification of a user's actuator from fault-free recordings (ROS-free).

``fdi identify`` (:mod:`fdi_ros.tools.identify`) reads bags (:mod:`.data`), fits the soft
model's physical parameters and the noise levels σ_n, σ_s, σ_d by prediction-error
identification over the compiled one-step predictor (:mod:`.fit`, :mod:`.predictor`), says
which parameters the data cannot determine and why (:mod:`.parameters`), tests the fit
(:mod:`.diagnostics`) and writes the estimator YAML and figures (:mod:`.report`).
:mod:`.example` generates the worked example of docs/IDENTIFY.md.
"""
