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


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return True
    except OSError:
        return False


def ensure_numba_cache() -> None:
    """Give numba's compiled-function cache a writable folder when it would have none.

    numba caches beside the package, else in the user's cache folder; with
    neither writable (a read-only install, no writable HOME) every cached
    function fails to compile ("no locator available"). Then
    ``$NUMBA_CACHE_DIR`` is pointed at collide's cache folder, or at a
    per-user folder in the system's temporary folder. A value the user set is
    kept.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    package = Path(__file__).resolve().parent
    if _writable(package / "__pycache__"):
        return
    import tempfile

    for folder in (cache_dir() / "numba", Path(tempfile.gettempdir()) / f"collide-numba-{os.getuid()}"):
        if _writable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            return
