"""Simulated recordings with known contacts: motions, the sensor model, MuJoCo or Kane physics, scenarios.

May import: ``ftcollide.stages`` (surface geometry for contact placement, the calibration regressor for
excitation design), ``ftcollide.io``, ``ftcollide.robot`` and ``ftcollide.base``; not ``ftcollide.report``.
"""
