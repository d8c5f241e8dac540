"""Simulated recordings with known contacts: motions, the sensor model, MuJoCo or Kane physics, scenarios.

May import: ``pipeline.stages`` (surface geometry for contact placement, the calibration regressor for
excitation design), ``pipeline.io``, ``pipeline.robot`` and the ground modules; not ``pipeline.report``.
"""
