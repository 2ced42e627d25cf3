"""The detailed report's own bisection: stable up to its limit is said so, never a CCT."""
from dess.config.scenario import Scenario
from dess.studies.paper_detailed import plant_cct


def test_plant_cct_stable_to_limit_is_not_a_cct():
    sc = Scenario(model="detailed", controller="pss", tf_s=1.0)
    r = plant_cct(sc, tol=0.01, hi=0.03)
    assert r.status == "stable_to_limit" and r.cct_s is None and r.lo_s == 0.03
    assert r.describe().startswith("stable up to t_max = 0.030 s")
    assert r.to_dict()["stable_up_to_s"] == 0.03
