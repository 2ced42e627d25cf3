"""Detailed machine dynamics: GENROU / two-axis machines, static and DC1A exciters, PSS4B (MB-PSS)
and PSS1A stabilisers, optional TGOV1 governors, behind the classical plant's loop API."""
from plant_server.detailed._cache import guard as _guard

_guard()

from plant_server.detailed.plant import DT_MAX, DetailedPlant, effective_pss, load_machine_data  # noqa: E402

__all__ = ["DetailedPlant", "DT_MAX", "effective_pss", "load_machine_data"]
