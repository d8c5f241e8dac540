"""collide: force compensation and collision localization from a base-mounted F/T sensor.

The stages, in the order data flows: ``ingest`` → ``derivatives`` →
``compensate`` (``kinematics``, ``dynamics``) → detect → locate → evaluate →
report. ``model`` holds the robot description every stage shares.
"""

from __future__ import annotations

__version__ = "0.1.0"
