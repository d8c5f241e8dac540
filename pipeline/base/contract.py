"""Names the data contract fixes (docs/reference.md, "Formats"): the wrench's axes, the compensation stages.

Ground level: any package may import it; it imports nothing of collide.
"""

from __future__ import annotations

WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")  # N, N·m; forces first, moments about the frame's origin
STAGES = ("bias", "gravity", "inertia")  # what compensation subtracts, in this order
