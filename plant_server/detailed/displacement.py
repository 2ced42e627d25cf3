"""The displacement transform of low-inertia studies, ``[model] ibr_share`` (detailed model only).

A share s_i in [0, 1) of machine i's power-flow dispatch S_g,i (P and Q) becomes an inverter-based unit at the
same bus (REGCA1 + REECA1 with the default data of renewables.REGCA1 / REECA1, rated s_i times the machine's
rating; ANDES 2.0's defaults except Lvplsw = 0 and Imax = 1.1, renewables.py says why); the machine keeps
(1 - s_i) S_g,i and its rating is scaled by (1 - s_i): inertia and damping
(system base) times (1 - s_i), reactances (system base) divided by (1 - s_i), governor gain and valve limits times
(1 - s_i). The network, the power flow, the machine's storage unit and its agent are unchanged (the storage
limit stays limit_frac of the bus's whole P_m, machine and unit, as without the transform: only the inertia and
the machine's share change). Inverter units are not agents.

Machine rating: a PSS/E case's MBASE; the built-in ieee39 (whose MATPOWER mBase is 100 MVA for every machine)
uses max(P_max, |S_g|), the machine's capacity or its dispatch where that is larger (the slack at bus 31).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from dess.config.errors import UsageError
from plant_server.detailed.renewables import REECA1, REGCA1, fill_ibr_params

_REACTANCES = ("xd_pu", "xq_pu", "xdp_pu", "xqp_pu", "xdpp_pu", "xqpp_pu", "xl_pu")


def shares(sc, case) -> np.ndarray:
    """The share of each generator (case order): sc.ibr_share, overridden per generator bus by sc.ibr_share_gen."""
    s = np.full(case.n_gen, float(sc.ibr_share))
    buses = [int(b) for b in case.gen_buses]
    for bus, v in (sc.ibr_share_gen or {}).items():
        if int(bus) not in buses:
            raise UsageError(f"ibr_share_gen: no generator at bus {bus} in case {case.name}")
        s[[k for k, b in enumerate(buses) if b == int(bus)]] = float(v)
    for k, key in enumerate(case.gen_ids if case.dyn else ()):
        if "converter" in case.dyn.get(key, {}):
            s[k] = 0.0                       # a dyr REGCA1 unit already: nothing to displace
    return s


def scaled_machines(m: dict, s: np.ndarray) -> dict:
    """Machine table (machines_detailed.csv columns) of the remaining machines: H x (1 - s), reactances / (1 - s)."""
    if not np.any(s > 0):
        return m
    out = dict(m)
    out["H_s"] = np.asarray(m["H_s"], float) * (1.0 - s)
    for c in _REACTANCES:
        out[c] = np.asarray(m[c], float) / (1.0 - s)
    return out


def scaled_case(case, s: np.ndarray):
    """A PSS/E case whose machines' MBASE is scaled by (1 - s) (their pu data then scale as the module says)."""
    if not np.any(s > 0):
        return case
    gen = dict(case.gen)
    gen["mBase_MVA"] = np.asarray(case.gen["mBase_MVA"], float) * (1.0 - s)
    return dataclasses.replace(case, gen=gen)


def add_units(P: np.ndarray, case, S_gen: np.ndarray, s: np.ndarray, alone=()) -> np.ndarray:
    """Fill the IBR rows of every column with s > 0; returns each unit's injection s S_g (complex, system base).
    ``alone``: columns that are a dyr REGCA1 + REECA1 unit already (their whole S_g; the share does not apply)."""
    sb = float(case.base_mva)
    if case.dyn:
        rating = np.asarray(case.gen["mBase_MVA"], float)
    else:
        rating = np.maximum(np.asarray(case.gen["Pmax_MW"], float), np.abs(S_gen) * sb)
    s = np.array(s, float)
    s[list(alone)] = 0.0
    for k in np.nonzero(s > 0)[0]:
        fill_ibr_params(P, k, REGCA1, REECA1, s[k] * rating[k] / sb)
    out = s * S_gen
    out[list(alone)] = S_gen[list(alone)]
    return out
