"""The software versions every process reports (the ``dess.versions`` metadata record and the
plant's config message): dess, zenoh, python, mcap, the git revision of the source tree."""
from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


def git_revision(repo_dir: str | os.PathLike | None = None) -> str:
    """``git rev-parse HEAD`` of the source tree (``+dirty`` if modified), or ``""``."""
    d = Path(repo_dir) if repo_dir is not None else Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(d), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=2.0)
        if rev.returncode != 0:
            return ""
        out = rev.stdout.strip()
        st = subprocess.run(["git", "-C", str(d), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=2.0)
        if st.returncode == 0 and st.stdout.strip():
            out += "+dirty"
        return out
    except (OSError, subprocess.SubprocessError):
        return ""


def versions_metadata() -> dict[str, str]:
    """The ``dess.versions`` metadata record."""
    from dess import __version__ as dess_version
    try:
        from importlib.metadata import version
        zenoh_version = version("eclipse-zenoh")
    except Exception:           # not installed (writing an MCAP file alone does not need it)
        zenoh_version = ""
    from mcap import __version__ as mcap_version    # mcap >= 1.6 (pyproject) has it
    return {
        "dess": dess_version,
        "zenoh": zenoh_version,
        "python": platform.python_version(),
        "mcap": str(mcap_version),
        "git_revision": git_revision(),
        "host": platform.node(),
    }
