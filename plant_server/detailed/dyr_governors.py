"""The detailed model's governor rows from the PSS/E dyr records IEESGO, HYGOV and GAST (called by dyr.py's
governor registry; the models: governor_psse.py). PSS/E parameters are on the machine base MBASE; zi = M_B/S_b.

* IEESGO -> GOV_IEESGO: K1, PMAX, PMIN x M_B/S_b. Refused with the record's line: T3 <= 0, a negative time
  constant, PMAX < PMIN.
* HYGOV -> GOV_HYGOV, on the machine base (P_m x M_B/S_b). Refused with the record's line: r, Tr, Tf, Tg, TW, At or
  VELM not positive, R or qNL negative, GMAX < GMIN.
* GAST -> GOV_GAST: gain M_B/(S_b R), AT, VMAX, VMIN, Dturb x M_B/S_b. Refused with the record's line: R, T1, T2 or
  T3 not positive, VMAX < VMIN.
Each checked alone against ANDES 2.0 on Kundur (validation/andes_models.py ieesgo, hygov, gast; HYGOV and IEESGO
on data where ANDES's implementation equals PSS/E's, see governor_psse.py).
"""
from __future__ import annotations

from dess.config.errors import UsageError
from plant_server.detailed import layout as L


def _check_gov(where, g, positive=(), nonneg=(), limits=()) -> None:
    """A governor record's time constants and limits (one line naming the record, exit 2)."""
    for nm in positive:
        if not g[nm] > 0:
            raise UsageError(f"{where}: {nm} = {g[nm]:g}: must be positive (the model divides by it)")
    for nm in nonneg:
        if g[nm] < 0:
            raise UsageError(f"{where}: {nm} = {g[nm]:g}: must not be negative")
    for hi, lo in limits:
        if g[hi] < g[lo]:
            raise UsageError(f"{where}: inverted limits {hi} {g[hi]:g} < {lo} {g[lo]:g}")


def _ieesgo(P, k, where, g, zi) -> None:
    _check_gov(where, g, ("T3",), ("T1", "T2", "T4", "T5", "T6"), (("PMAX", "PMIN"),))
    P[L.P_GOV, k] = L.GOV_IEESGO
    P[L.P_KGOV, k] = g["K1"] * zi
    P[L.P_GT1, k], P[L.P_GT2, k], P[L.P_GT3, k] = g["T1"], g["T2"], g["T3"]
    P[L.P_GT4, k], P[L.P_GT5, k], P[L.P_GT6, k] = g["T4"], g["T5"], g["T6"]
    P[L.P_GSK2, k], P[L.P_GSK3, k] = g["K2"], g["K3"]
    P[L.P_GVMAX, k], P[L.P_GVMIN, k] = g["PMAX"] * zi, g["PMIN"] * zi


def _hygov(P, k, where, g, zi) -> None:
    _check_gov(where, g, ("r", "Tr", "Tf", "Tg", "TW", "At", "VELM"), ("R", "qNL"),
               (("GMAX", "GMIN"),))
    P[L.P_GOV, k] = L.GOV_HYGOV                  # on the machine base (governor_psse.py), P_m x GZI
    P[L.P_GR, k], P[L.P_GRT, k], P[L.P_GVELM, k] = g["R"], g["r"], g["VELM"]
    P[L.P_GT1, k], P[L.P_GT2, k], P[L.P_GT3, k], P[L.P_GT4, k] = g["Tf"], g["Tr"], g["Tg"], g["TW"]
    P[L.P_GVMAX, k], P[L.P_GVMIN, k] = g["GMAX"], g["GMIN"]
    P[L.P_GAT, k], P[L.P_GDT, k], P[L.P_GQNL, k], P[L.P_GZI, k] = g["At"], g["Dturb"], g["qNL"], zi


def _gast(P, k, where, g, zi) -> None:
    _check_gov(where, g, ("R", "T1", "T2", "T3"), (), (("VMAX", "VMIN"),))
    P[L.P_GOV, k] = L.GOV_GAST
    P[L.P_KGOV, k] = zi / g["R"]
    P[L.P_GT1, k], P[L.P_GT2, k], P[L.P_GT3, k] = g["T1"], g["T2"], g["T3"]
    P[L.P_GLIM, k], P[L.P_GKT, k] = g["AT"] * zi, g["KT"]
    P[L.P_GVMAX, k], P[L.P_GVMIN, k] = g["VMAX"] * zi, g["VMIN"] * zi
    P[L.P_GDT, k] = g["Dturb"] * zi


PSSE_GOVERNORS = {"IEESGO": _ieesgo, "HYGOV": _hygov, "GAST": _gast}   # dyr model -> its mapping
