"""The classical machine table (``Case.mach``: x'_d, H, D on the system base) from dyr records.

GENCLS: H and D from the record, x'_d = ZSORCE's X of the raw generator record (as ANDES
does: GENCLS has no reactance of its own). GENROU / GENSAL: x'_d = X'd and H (and D) from the
record. Every value is on the machine base MBASE in the file and is converted here to the
system base S_b: x_sys = x S_b / MBASE, H_sys = H MBASE / S_b, D_sys = D MBASE / S_b (D in pu
power per pu speed).
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from dess.config.errors import UsageError


def classical_table(case, dyn: dict, dyr_name: str) -> tuple[dict, list[str]]:
    """(mach columns in generator order, notes for the summary: text, or (model, text) for one model's runs)."""
    sb = case.base_mva
    mb = np.asarray(case.gen["mBase_MVA"], float)
    xdp, H, D, models, ibr = [], [], [], Counter(), []
    for k, key in enumerate(case.gen_ids):
        rec = dyn.get(key, {}).get("machine")
        if rec is None and "converter" in dyn.get(key, {}):
            ibr.append(k)                # a REGCA1 + REECA1 unit (detailed model only; plant_server/classical.py)
            xdp.append(np.inf)
            H.append(np.nan)
            D.append(0.0)
            continue
        if rec is None:
            raise UsageError(f"{dyr_name}: no machine record (GENCLS, GENROU, GENSAL) for machine "
                             f"{key[1]!r} at bus {key[0]}")
        m = rec["model"]
        models[m] += 1
        x = case.gen["zx_pu"][k] if m == "GENCLS" else rec["Xd1"]
        if not x > 0:
            raise UsageError(f"{dyr_name}: machine {key[1]!r} at bus {key[0]} has x'd = {x} "
                             f"({'ZSORCE X of the raw' if m == 'GENCLS' else m + ' Xd1'}): must be positive")
        if not rec["H"] > 0:
            raise UsageError(f"{dyr_name}: machine {key[1]!r} at bus {key[0]} has H = {rec['H']}: must be positive")
        xdp.append(x * sb / mb[k])
        H.append(rec["H"] * mb[k] / sb)
        D.append(rec["D"] * mb[k] / sb)
    what = ", ".join(f"{n} {m}" for m, n in sorted(models.items()))
    notes = [f"machines from {dyr_name} ({what}), converted from each machine's MBASE to the {sb:g} MVA system base",
             ("classical", f"--model classical takes x'd{' (GENCLS: the raw ZSORCE X)' if models['GENCLS'] else ''}, "
                           f"H and D from them")]       # (model, note): said only when that model runs
    return {"bus": case.gen["bus"].copy(), "xdp_pu": np.array(xdp), "H_s": np.array(H),
            "D_pu": np.array(D), "ibr_only": np.isin(np.arange(len(xdp)), ibr)}, notes
