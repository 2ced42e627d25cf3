"""The shared child-process environment runs this checkout's dess."""
import subprocess
import sys

from helpers import REPO, subprocess_env


def test_subprocess_env_runs_this_checkout(dess_env):
    assert dess_env["PYTHONPATH"] == subprocess_env()["PYTHONPATH"]
    out = subprocess.run([sys.executable, "-c", "import dess; print(dess.__file__)"], env=dess_env,
                         capture_output=True, text=True, timeout=60, cwd="/")
    assert out.stdout.strip() == str(REPO / "dess" / "__init__.py") and dess_env["PYTHONUNBUFFERED"] == "1"
