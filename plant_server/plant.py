"""The plant for a scenario: the registry from ``Scenario.model`` to the plant class.

``make_plant`` is what the simulator and the plant process call; ``Plant`` (classical),
``SimResult`` and ``shared_network`` are re-exported here for the modules that import them
from this name.
"""
from __future__ import annotations

from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.base import PlantBase, SimResult, _shared_network, shared_network
from plant_server.case import Case
from plant_server.classical import Plant
from plant_server.detailed.plant import DetailedPlant

__all__ = ["PLANTS", "Plant", "PlantBase", "SimResult", "_shared_network", "make_plant", "shared_network"]

PLANTS: dict[str, type[PlantBase]] = {"classical": Plant, "detailed": DetailedPlant}   # keys: MODELS


def make_plant(sc: Scenario, case: Case | None = None, stop_when_unstable: bool = False) -> PlantBase:
    """The plant of ``sc.model`` for ``sc`` (on ``case``, default the IEEE 39-bus case)."""
    try:
        cls = PLANTS[sc.model]
    except KeyError:
        raise UsageError(f"unknown model {sc.model!r} ({' or '.join(PLANTS)})") from None
    return cls(sc, case=case, stop_when_unstable=stop_when_unstable)
