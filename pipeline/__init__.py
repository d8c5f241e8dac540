"""collide: force compensation and collision localization from a base-mounted F/T sensor.

Subsystems, each a package that imports only those listed before it:

- ground modules (``errors``, ``atomic``, ``memory``, ``cache``): used by all, import nothing of collide;
- ``robot``: the robot's description and its mechanics (model and loaders, meshes, kinematics, dynamics,
  the generated kernels);
- ``io``: reading logs (CSV, Parquet, MCAP) and describing them (``inspect``);
- ``stages``: the method in the order data flows: derivatives → compensate → detect → locate, the streaming
  driver of detection and localization, the events document, and calibration (``identify``);
- ``report`` and ``sim``: evaluation against truth and the report folder; simulated recordings;
- ``run`` and ``batch``: one log through the whole pipeline, and many logs.

``tests/test_layering.py`` holds the layering true.
"""

from __future__ import annotations

from .cache import ensure_numba_cache

__version__ = "0.1.0"

ensure_numba_cache()  # before any module compiles: a read-only install must still run
