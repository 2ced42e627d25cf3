"""The image definition: a pinned base, a lean build context, the wheel installed (no engine here,
so the files are checked as text)."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_base_image_pinned_by_version_and_digest():
    text = (ROOT / "Dockerfile").read_text()
    images = re.findall(r"^ARG PYTHON_IMAGE=(\S+)", text, re.M)
    assert len(images) == 1
    assert re.fullmatch(r"python:3\.11\.\d+-slim-\w+@sha256:[0-9a-f]{64}", images[0]), images[0]
    froms = re.findall(r"^FROM (\S+)", text, re.M)
    assert froms and all(f == "${PYTHON_IMAGE}" for f in froms), froms


def test_image_installs_the_wheel_not_the_tree():
    text = (ROOT / "Dockerfile").read_text()
    assert re.search(r"pip wheel --no-deps -w /wheels", text)
    assert re.search(r"pip install \"\$\(ls /wheels/dess-\*\.whl\)\$\{EXTRAS\}\"", text)   # + optional extras
    assert not re.search(r"pip install (-e )?/(app|src)\b", text)


def test_dockerignore_keeps_venv_logs_and_git_out():
    lines = {l.strip() for l in (ROOT / ".dockerignore").read_text().splitlines()
             if l.strip() and not l.startswith("#")}
    assert {".git", ".venv", "logs"} <= lines
