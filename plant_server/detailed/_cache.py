"""Numba's on-disk cache (``cache=True``) keys a compiled function on its own source file only: a kernel that
calls njit functions of *other* modules (kernel.rhs -> machines/exciters/pss/governor) keeps a stale machine code
when one of those modules changes. Guard: hash every source file of this package; when the hash differs from the
one stored beside the cache, delete this package's cache files before anything is compiled or loaded (numba reads
the cache lazily, at the first call)."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _cache_dir() -> Path:
    """Where numba keeps this package's cache: beside the sources, or under NUMBA_CACHE_DIR in the
    directory numba names ``<package dir name>_<sha1 of its absolute path>``."""
    alt = os.environ.get("NUMBA_CACHE_DIR")
    if not alt:
        return HERE / "__pycache__"
    src = os.path.dirname(os.path.abspath(__file__))
    return Path(os.path.abspath(alt)) / f"{os.path.basename(src)}_{hashlib.sha1(src.encode()).hexdigest()}"


def guard() -> None:
    try:
        h = hashlib.sha256()
        for p in sorted(HERE.glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
        from plant_server import model as _m         # the shared njit() helper lives there
        h.update(Path(_m.__file__).read_bytes())
        digest = h.hexdigest()
        cache_dir = _cache_dir()
        stamp = cache_dir / "numba_sources.sha256"   # beside the cache: a kept NUMBA_CACHE_DIR stays valid
        if stamp.exists() and stamp.read_text().strip() == digest:
            return
        for f in list(cache_dir.glob("*.nbi")) + list(cache_dir.glob("*.nbc")):
            try:
                f.unlink()
            except OSError:
                pass
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest + "\n")
    except OSError:                                     # read-only install: numba falls back as usual
        pass
