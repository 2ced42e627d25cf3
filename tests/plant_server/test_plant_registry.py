"""make_plant picks the plant class of the scenario's model; check_event is the one bus/line check."""
from __future__ import annotations

import pytest

from dess.config.errors import UsageError
from dess.config.scenario import MODELS, Scenario
from plant_server.base import PlantBase
from plant_server.case import check_event, load_case
from plant_server.plant import PLANTS, Plant, make_plant


def test_registry_covers_every_model():
    assert tuple(PLANTS) == MODELS and PLANTS["classical"] is Plant
    assert all(issubclass(cls, PlantBase) for cls in PLANTS.values())


def test_make_plant_builds_the_models_plant():
    sc = Scenario(tf_s=2 / 60, fault_bus=None, trip=[])
    for model in MODELS:
        p = make_plant(sc.replace(model=model))
        assert isinstance(p, PLANTS[model]) and p.n_gen == 10 and not p.done
        p.advance([0.0] * 10)
        assert p.done and p.result().t[-1] == pytest.approx(2 / 60)


@pytest.mark.parametrize("changes,msg", [({"fault_bus": 99}, "unknown bus 99"),
                                         ({"trip": [[1, 5]]}, "no line 1-5"),
                                         ({"fault_bus": None, "trip": [[2, 25], [1, 5]]}, "no line 1-5")])
def test_check_event(changes, msg):
    case = load_case()
    check_event(case, Scenario())
    with pytest.raises(UsageError, match=msg):
        check_event(case, Scenario().replace(**changes))
    with pytest.raises(UsageError, match=msg):
        make_plant(Scenario().replace(**changes))
