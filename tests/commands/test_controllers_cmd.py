"""``dess controllers [SPEC ...]``: only the controllers asked about when some are named, each plug-in
with the [hash12] of its source that outputs and figure titles carry (docs/controllers.md)."""
import hashlib
from pathlib import Path

from dess.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "controllers"


def test_named_plugin_alone_with_its_source_hash(capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    sha = hashlib.sha256((EXAMPLES / "mylaws.py").read_bytes()).hexdigest()
    assert main(["controllers", "mylaws:PowerSharing"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"mylaws:PowerSharing [{sha[:12]}]  (module; neighbours")
    assert f"(SHA-256 {sha})" in lines[1]
    specs = [ln.split()[0] for ln in lines if ln and not ln.startswith(" ") and not ln.startswith("select")]
    assert specs == ["mylaws:PowerSharing"]
    assert main(["controllers", "coop", "mylaws:PConsensus", "coop"]) == 0
    lines = capsys.readouterr().out.splitlines()
    specs = [ln.split()[0] for ln in lines if ln and not ln.startswith(" ") and not ln.startswith("select")]
    assert specs == ["coop", "mylaws:PConsensus"]


def test_without_names_every_builtin(capsys):
    assert main(["controllers"]) == 0
    lines = capsys.readouterr().out.splitlines()
    specs = [ln.split()[0] for ln in lines if ln and not ln.startswith(" ") and not ln.startswith("select")]
    assert specs[:5] == ["none", "local", "coop", "pfl", "pss"]
    assert not any("[" in ln.split("(")[0] for ln in lines if ln.split() and ln.split()[0] in specs[:5])
