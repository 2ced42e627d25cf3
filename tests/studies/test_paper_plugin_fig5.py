"""dess paper with a plug-in: Fig. 5 has the plug-in's line, named spec(params) [hash12], and figure
titles name it so (docs/controllers.md, "Outputs name the law")."""
import hashlib
from pathlib import Path

import numpy as np

from dess.config.scenario import Scenario

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "controllers"


def test_fig5_sweeps_add_the_featured_plugin_and_titles_name_it(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    from dess.studies.paper_common import fig5_sweeps
    from dess.studies.plots import control_text
    h = hashlib.sha256((EXAMPLES / "mylaws.py").read_bytes()).hexdigest()[:12]
    base = Scenario(controller="mylaws:PConsensus", params={"k_cp": 0.1}, tf_s=2.0)
    name = f"mylaws:PConsensus(k_cp=0.1) [{h}]"
    sweeps = fig5_sweeps(base, [("coop", "coop", {})], np.array([0.05, 0.1]), tmp_path, quiet=True)
    assert list(sweeps) == ["coop", name] and len(sweeps[name]) == 2
    assert (tmp_path / "fig5.png").stat().st_size > 0
    assert control_text(base).startswith(name + ", storage at the terminal bus")
    assert control_text(Scenario(controller="coop", params={"k_cp": 0})).startswith("coop(k_cp=0), ")
    assert "[" not in control_text(Scenario(controller="coop"))
    # a built-in featured controller is not drawn twice
    assert list(fig5_sweeps(Scenario(controller="pfl", tf_s=2.0), [("pfl", "pfl", {})], np.array([0.05]),
                            tmp_path, quiet=True)) == ["pfl"]
