"""What several test modules share (importable as ``helpers``: tests/conftest.py puts this folder
on sys.path)."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment of a child ``python -m dess.cli ...``: this checkout first on PYTHONPATH
    (it shadows an installed copy), unbuffered output (a test reads the child's lines as they come),
    plus ``extra``. MPLBACKEND=Agg comes from conftest's os.environ."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env
