"""The wheel holds the whole project: built, installed into an empty folder outside the checkout,
every module of the project imports from there (the editable install cannot fill a gap)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dess", "plant_server", "agents", "topology")

# run inside the empty folder: no editable finder, no checkout on sys.path (but the interpreter's own
# site-packages, even where the environment lives inside the checkout, python3 -m venv .venv); import
# every module named on the command line and say where each came from, and where the shipped studies are
_IMPORT_ALL = r"""
import importlib, json, sys
root, env = sys.argv[1], (sys.prefix, sys.base_prefix)
sys.meta_path = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path = [p for p in sys.path if any(p == e or p.startswith(e + "/") for e in env)
            or (p != root and not p.startswith(root + "/"))]
sys.path.insert(0, sys.argv[2])
files = {}
for name in sys.argv[3:]:
    files[name] = importlib.import_module(name).__file__
from dess.studies.paper_choices import default_study
files["studies"] = {m: str(default_study(m)) for m in ("classical", "detailed")}
from dess.studies.study import code_version
files["code_version"] = code_version()
print(json.dumps(files))
"""


def _modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def test_wheel_installs_every_module_and_data(tmp_path):
    # build from a copy: a build/ folder left in the checkout could carry stale modules into the wheel
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "logs", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(src)], check=True, capture_output=True, cwd=tmp_path)
    (wheel,) = wheels.glob("dess-*.whl")
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
                    str(wheel)], check=True, capture_output=True, cwd=tmp_path)
    names = _modules()
    assert "plant_server.detailed.plant" in names
    out = subprocess.run([sys.executable, "-c", _IMPORT_ALL, str(ROOT), str(target), *names],
                         capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    files = json.loads(out.stdout)
    # the study files dess paper runs for its unstated-choices section (package data: a link in the checkout)
    assert files.pop("studies") == {m: str(target / "dess" / "studies" / "shipped" / f) for m, f in
                                    (("classical", "paper_choices.toml"), ("detailed", "paper_choices_detailed.toml"))}
    # the install's code version is the checkout's (a study's cache keys and the Dask workers' check)
    from dess.studies.study import code_version
    assert files.pop("code_version") == code_version()
    outside = {n: f for n, f in files.items() if not f.startswith(str(target))}
    assert not outside, f"imported from outside the install: {outside}"
    # package data the model and the graphs read at run time
    for rel in ("plant_server/data/case39_bus.csv", "plant_server/data/machines_detailed.csv",
                "topology/paper.toml"):
        assert (target / rel).is_file(), rel
