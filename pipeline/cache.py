"""Where collide keeps what it can compute again: generated kernels, mesh fits.

Ground level: any package may import it; it imports nothing of `pipeline`.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$COLLIDE_CACHE_DIR``, else ``~/.cache/collide``. It may not exist or be writable; callers fall back."""
    env = os.environ.get("COLLIDE_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "collide"
