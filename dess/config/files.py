"""File helpers: JSON that never holds NaN or numpy types, one atomic writer (a temporary
file in the same folder, then a rename: a reader never sees half a file), and the one reader of
an input file that fails as a usage error (one line, exit 2) naming the file and why."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path


def _jsonable(o):
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_json(obj, **kw) -> str:
    """JSON text of ``obj``; numpy scalars / arrays converted, NaN and inf written as null."""
    return json.dumps(_denan(obj), default=_jsonable, **kw)


def _denan(obj):
    if hasattr(obj, "dtype") and hasattr(obj, "tolist"):      # numpy scalar or array
        obj = obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k) if not isinstance(k, str) else k: _denan(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_denan(v) for v in obj]
    return obj


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_write_bytes`)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, obj) -> Path:
    return atomic_write_text(path, to_json(obj, indent=2, sort_keys=True) + "\n")


def atomic_write_bytes(path, data: bytes, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename (a reader
    never sees half a file; the temporary file is removed if the write fails). ``mode``: the
    file's permissions from its creation on (e.g. 0o600 for credentials)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666 if mode is None else mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)          # whatever the umask
        os.replace(tmp, p)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return p


def read_input(path, what: str = "") -> bytes:
    """The bytes of the input file ``path``, or a UsageError "cannot read [WHAT ]PATH: reason"
    (``what``: e.g. "scenario file")."""
    from dess.config.errors import UsageError
    try:
        return Path(path).read_bytes()
    except OSError as e:
        raise UsageError(f"cannot read {what + ' ' if what else ''}{path}: {e.strerror or e}") from None


def read_input_text(path, what: str = "", errors: str = "replace") -> str:
    """:func:`read_input` decoded as UTF-8 (``errors`` as for ``bytes.decode``)."""
    return read_input(path, what).decode("utf-8", errors)


def read_toml(path, what: str) -> dict:
    """The TOML file ``path`` as a dict, or a UsageError: cannot read it, or "WHAT PATH is not
    valid TOML: why" (not UTF-8 included)."""
    import tomllib
    from dess.config.errors import UsageError
    raw = read_input(path, what)
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UsageError(f"{what} {path} is not valid TOML: {e}") from None


def check_out_dir(out) -> Path:
    """``out`` as a Path once it is known that a directory can be made and written there: the
    path, or its nearest existing ancestor, is a directory we can create a file in. Checked
    before any work, with a probe file that is removed at once (nothing stays behind)."""
    import errno
    import tempfile
    from dess.config.errors import UsageError
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {out} exists and is not a directory")
    base = p
    while not base.exists():
        if base.parent == base:
            break
        base = base.parent
    if not base.is_dir():
        raise UsageError(f"--out {out}: {base} is a file, not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".dess-probe-", dir=base)
    except OSError as e:
        why = "not writable" if e.errno == errno.ENOENT else (e.strerror or str(e))
        raise UsageError(f"--out {out}: cannot write in {base} ({why})") from None
    os.close(fd)
    os.unlink(probe)
    return p


def check_out_file(path, what: str) -> Path:
    """An output file a process writes only at its end (e.g. an agent's --stats-out), checked
    before it starts and without making anything: not a folder, and the nearest existing folder
    on its path writable (a probe file, removed at once). UsageError "cannot write WHAT PATH:
    why" otherwise."""
    import tempfile
    from dess.config.errors import UsageError
    p = Path(path)
    base = p.parent
    while not base.exists() and base.parent != base:
        base = base.parent
    try:
        if p.is_dir():
            raise IsADirectoryError(21, "it is a folder")
        if not base.is_dir():
            raise NotADirectoryError(20, f"{base} is a file, not a folder")
        fd, probe = tempfile.mkstemp(prefix=".dess-probe-", dir=base)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"cannot write {what} {p}: {e.strerror or e}") from None
    return p
