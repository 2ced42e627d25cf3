import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "tests"))        # the shared test helpers: ``from helpers import ...``
os.environ.setdefault("MPLBACKEND", "Agg")

from helpers import subprocess_env  # noqa: E402


@pytest.fixture
def dess_env() -> dict[str, str]:
    """The environment for a child ``python -m dess.cli`` (helpers.subprocess_env)."""
    return subprocess_env()
