"""The detailed model's parameter rows from a case's PSS/E dyr records (``Case.dyn``, read by
plant_server/cases/psse_dyr.py: PSS/E parameters on the machine base MBASE of the raw's generator record).

Per machine, what each record becomes (S_b: system base, M_B: the machine's MBASE, z = S_b / M_B):

* GENROU -> MODEL 0 (machines.py, the ANDES/OpenIPSL form), reactances x z, x''_q = x''_d (PSS/E GENROU has one
  X''), H M_B/S_b, D M_B/S_b (pu power per pu speed), R_a = 0 (the raw's ZSORCE R must be 0).
  ``--machine twoaxis``: MODEL 1 with the same x_d, x_q, x'_d, x'_q, T'_d0, T'_q0 (sub-transient dropped).
* GENSAL -> MODEL 0 with x'_q = x_q (and T'_q0 = 1 s, unused): e'_d then stays 0 and the q-axis damper obeys
  T''_q0 dpsi''_q/dt = -psi''_q + (x_q - x''_q) I_q, GENSAL's single q-axis circuit; x''_q = x''_d; the d axis is
  GENROU's. ANDES 2.0 has no GENSAL, but its GENROU with X'q = Xq is this circuit: checked against it without
  saturation (validation/andes_models.py, variant gensal). GENSAL's saturation (psi''_d only) is checked by
  nothing: it runs with a warning and is refused under --strict.
* GENCLS -> MODEL 2: constant emf behind x'_d = the raw's ZSORCE X (as ANDES), H and D from the record; no exciter
  or stabiliser even if the file gives one (a warning); a TGOV1 acts on its P_m as on any machine (as ANDES).
* Saturation (GENROU/GENSAL S10 = S(1.0), S12 = S(1.2)): quadratic S_e(psi) = B (psi - A)^2 / psi through
  (1.0, S10), (1.2, S12) (machines.py; ANDES's ExcQuadSat), GENROU on |psi''|, GENSAL on |psi''_d|. S10 = 0 is no
  saturation (as ANDES); S10 < 0, S12 < 0, or S10 > 0 with 1.2 S12 <= S10 (no quadratic through the points; ANDES
  would read S12 = 0 as 1) are refused with the record's line. --machine twoaxis drops it (a warning).
* IEEEX1 -> EXC 2 (exciters.py, DC1A) with constant regulator limits VRMIN, VRMAX (PSS/E's IEEEX1; ANDES 2.0
  declares V_t-scaled ones but integrates these), TF = TF1, E_fd saturation from (E1, SE1, E2, SE2) (none when SE1
  or SE2 is 0); SWITCH ignored.
* IEEET1 -> the same, without the lead-lag (IEEET1 has no TB, TC), TF1 = TF; VRMAX = 0 is no upper limit (999, as
  ANDES).
* SEXS -> EXC 1: lead-lag T_C = TA/TB x T_B over T_B, K / (1 + s T_E) held in [EMIN, EMAX] (non-windup), T_R = 0.
* EXST1 -> EXC 1: T_R, input limiter [VIMIN, VIMAX], lead-lag T_C/T_B, K_A/(1 + s T_A) without state limits, E_fd
  clipped to [V_t VRMIN, V_t VRMAX], rate feedback s K_F/(1 + s T_F) of E_fd. K_C (rectifier loading): warning.
* ESST1A -> EXC 1: as EXST1 with the regulator held in [VAMIN, VAMAX] (non-windup) and E_fd clipped to
  [V_t VRMIN, V_t VRMAX]; PSS at the summing point (VOS = 1). Not modelled (warning): a second lead-lag with
  TC1 != TB1, K_C, the field-current limiter (K_LR), a UEL, VOS = 2.
* IEEEST -> PSS_PSS1A (pss.py, PSS1A form), speed input (MODE 1) or electrical power on MBASE (MODE 3, P_e S_b/M_B,
  as ANDES's te/SnSb; other modes refused): K_S T5/T6 x s T6/(1 + s T6) x
  two lead-lags T1/T2, T3/T4, output in [LSMIN, LSMAX]. Not modelled (warning): the filter A1..A6, the output
  cut-off VCU/VCL.
* ESDC2A -> EXC_DC1A as IEEEX1, regulator limits V_t VRMIN, V_t VRMAX (VRMAX = 0: none, as ANDES), the regulator
  state held inside the moving limits (exciters.py). Refused with the record's line: KA, TA, TE, TF1 not positive,
  TR/TB/TC negative, VRMAX < VRMIN. Checked against ANDES 2.0 on Kundur (validation/andes_models.py esdc2aw: 0.010
  deg over 5 s) with TR = 0 and the limits out of reach; the differences left: ANDES's ESDC2A has no T_R (it sums
  the bus voltage, not its transducer's output), and on a V_t-scaled limit ANDES's E_fd rises faster than its own
  equation gives at its stored values (esdc2a0). Not modelled, as ANDES: PSS/E's rule for VRMAX = 0 and KE = 0
  (VRMAX = SE2 E2, VRMIN = -VRMAX, KE = VRMAX/(10 E_fd0) - S_E(E_fd0)); dess reads VRMAX = 0 as no upper limit
  and KE = 0 as zero, and says so in a warning.
* ESST3A -> EXC_ESST3A (exciters.py, as PSS/E and ANDES; THETAP in degrees; K_I, X_L on the machine-base current,
  as PSS/E: x z on the system base. ANDES's initialisation fails on Kundur (MBASE 900) with ieee14's K_I = 0.435,
  and passes with K_I = X_L = 0, consistent with ANDES feeding them the system-base current: the same only where
  MBASE = S_b, as on ieee14). Refused with the record's line: KA, KM,
  TM not positive, a negative time constant, inverted VI/VR/VM limits.
* ST2CUT -> PSS_ST2CUT (pss.py, as PSS/E and ANDES), speed (MODE 1) or electrical-power input (MODE 3, as IEEEST), MODE2 0 (other modes refused), with
  --pss pss1a (the file's stabilisers). Not modelled (a warning): the output cut-off VCU/VCL, T3 = 0. Refused with
  the record's line: T4 <= 0, a negative time constant, LSMAX < LSMIN.
* TGOV1 -> GOV_TGOV1 (governor.py): gain M_B/(S_b R), valve limits VMAX, VMIN x M_B/S_b, D_t x M_B/S_b, T1, T2, T3.
* IEEEG1 -> GOV_IEEEG1 (governor.py): K, PMAX, PMIN, UO, UC x M_B/S_b; K1..K8 normalised to sum 1 (as ANDES; a
  note when they do not). Not modelled (a warning): a second machine (JBUS != 0) and the low-pressure outputs
  K2, K4, K6, K8 (dropped, as ANDES does without a second machine). Refused with the record's line: T3 <= 0, a
  negative time constant, UO < UC, PMAX < PMIN, K1..K8 summing to 0.
* IEESGO, HYGOV, GAST -> GOV_IEESGO, GOV_HYGOV, GOV_GAST (governor_psse.py; mapped and checked in dyr_governors.py).

* REGCA1 + REECA1 (ibr branch) on a generator record with no machine record -> that column an inverter-based unit
  alone (renewables.py: currents and powers x M_B/S_b; the machine rows open: x_N = 1e12 pu, no current, rotor
  frozen; no exciter, PSS or governor; the plant counts the column out of service from t = 0: no angle in the
  criterion or metrics, no storage, its agent told "out"). Refused with the record's line: a zero or negative Tg, Tfltr, Trv, Tiq,
  inverted limits (Zerox/Brkpt, Lvpnt0/Lvpnt1, PMIN/PMAX, dbd1/dbd2, Vdip/Vup, Iqrmin/Iqrmax), Imax <= 0, any
  REECA1 flag not 0, a REGCA1 without REECA1, a REGCA1 beside a machine record. Checked against ANDES 2.0 on
  ieee14 (validation/andes_ibr.py --case ieee14).
* REPCA1 on such a unit -> its plant controller (plant_control.py: REECA1's Q_ext, P_ext; the regulated bus BUSR and
  the branch BUS1-BUS2 must carry generators, the network being reduced to the generator buses). Refused with the
  record's line: flags not 0/1, Tfltr, Tfv, Tp, Tg not positive, negative gains, inverted limits or limits not
  holding 0, a measured bus without a generator, a branch not ending at the unit's bus, a REPCA1 without its
  unit. Checked against ANDES 2.0 on ieee14 (validation/andes_repca1.py).

The scenario's fields on a dyr case: ``machine`` genrou = the file's machines, twoaxis = GENROU/GENSAL reduced to
two-axis; ``exciter`` none = every exciter removed, sexs (default) or dc1a = the file's exciters (the ieee39
tables are never used); ``pss`` none (default) = the file's stabiliser records unused, pss1a = the file's
IEEEST and ST2CUT records (IEEEST is PSS1A), pss4b = dess's MB-PSS settings on every machine with an exciter; ``governor`` off
(default) = no governor, on = the file's TGOV1, IEEEG1, IEESGO, HYGOV and GAST records (machines without one keep P_m constant); ``D`` unused
(the file's D).
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError
from plant_server.cases.psse_dyr import NO_REFERENCE
from plant_server.detailed import layout as L
from plant_server.detailed.dyr_governors import PSSE_GOVERNORS
from plant_server.detailed.exciters import quad_saturation
from plant_server.detailed.pss import fill_pss_params
from plant_server.detailed.renewables import fill_from_records
from plant_server.detailed.plant_control import fill_from_record as fill_plant_control

BIG = 1e9        # "no limit"

MACHINE_MODELS = ("GENROU", "GENSAL", "GENCLS")


def _name(key) -> str:
    return f"machine {key[1]!r} at bus {key[0]}"


class _Notes:
    """Warnings collected once per kind (with the machines they concern); --strict turns them into a refusal."""

    def __init__(self, dyr_name: str, strict: bool):
        self.dyr, self.strict = dyr_name, strict
        self.kinds: dict[str, list] = {}
        self.infos: dict[str, list] = {}
        self.unchk: dict[str, list] = {}

    def add(self, what: str, key) -> None:
        self.kinds.setdefault(what, []).append(key)

    def unchecked(self, what: str, key) -> None:
        """A model that runs but that nothing here has checked: a warning, refused under --strict."""
        self.unchk.setdefault(what, []).append(key)

    def info(self, what: str, key) -> None:
        """A data correction worth saying but not refused under --strict."""
        self.infos.setdefault(what, []).append(key)

    def lines(self) -> list[str]:
        out = []
        for what, keys in self.kinds.items():
            who = ", ".join(f"{b}:{m}" for b, m in keys[:6]) + (f" and {len(keys) - 6} more" if len(keys) > 6 else "")
            out.append(f"{self.dyr}: {what}, not modelled by the detailed plant (ignored): {who}")
        for what, keys in self.unchk.items():
            who = ", ".join(f"{b}:{m}" for b, m in keys[:6]) + (f" and {len(keys) - 6} more" if len(keys) > 6 else "")
            out.append(f"{self.dyr}: {what}, run unchecked (ignored): {who}")
        if self.strict and out:
            raise UsageError(out[0].replace("(ignored)", "(--strict)"))
        for what, keys in self.infos.items():
            out.append(f"{self.dyr}: {what}: " + ", ".join(f"{b}:{m}" for b, m in keys))
        return out


def fill_from_dyr(P: np.ndarray, case, sc, pss_type: str, omega_s: float,
                  pss_settings: dict | None = None) -> tuple[dict, list[str]]:
    """Every row of P from ``case.dyn`` for the scenario's choices (module docstring). Returns (info, notes):
    info = {"H_s": system-base inertia per machine, "models": {role: Counter of models in use},
            "runs": per machine the models it runs, "dropped": per machine its records not run (with why)}."""
    dyn = case.dyn
    dyr_name = Path(sc.dyr).name if getattr(sc, "dyr", None) else "dyr"
    notes = _Notes(dyr_name, bool(getattr(sc, "strict", False)))
    sb = float(case.base_mva)
    mb = np.asarray(case.gen["mBase_MVA"], float)
    n = case.n_gen
    H = np.zeros(n)
    used = {r: Counter() for r in ("machine", "exciter", "pss", "governor")}
    runs: list[list[str]] = [[] for _ in range(n)]
    dropped: list[list[str]] = [[f"{d} (not modelled{': no reference' if d in NO_REFERENCE else ''})"
                                 for d in dyn.get(key, {}).get("dropped", [])]
                                for key in case.gen_ids]
    if pss_type == "pss4b":
        fill_pss_params(P, "pss4b", settings4b=pss_settings)    # dess's MB-PSS settings; switched off below where no exciter
    else:
        fill_pss_params(P, "none")
    ibr_only: list[int] = []
    for k, key in enumerate(case.gen_ids):
        rec = dyn.get(key, {})
        z = sb / mb[k]
        m = rec.get("machine")
        if "converter" in rec:                   # a REGCA1 + REECA1 unit on this generator record (ibr branch)
            if m is not None:
                raise UsageError(f"{dyr_name}:{rec['converter']['line']}: REGCA1 on {_name(key)}, which has a "
                                 f"{m['model']} record too: one generator record is one machine or one unit")
            fill_from_records(P, k, {**rec, "_bus": key[0]}, mb[k] / sb, dyr_name)
            ibr_only.append(k)
            used["machine"]["REGCA1 + REECA1"] += 1
            runs[k].append("REGCA1 + REECA1")
            if "plant" in rec:                   # its REPCA1 plant controller (plant_control.py)
                runs[k].append(fill_plant_control(P, k, rec["plant"], case, key[0], mb[k] / sb, dyr_name))
                used["machine"]["REPCA1"] += 1
            continue
        if "plant" in rec:
            raise UsageError(f"{dyr_name}:{rec['plant']['line']}: REPCA1 on {_name(key)}, which has no REGCA1 + "
                             f"REECA1 unit: a plant controller drives an inverter-based unit")
        if m is None:
            raise UsageError(f"dyr: no machine record ({', '.join(MACHINE_MODELS)}) for {_name(key)}")
        H[k] = _machine(P, k, key, m, z, mb[k] / sb, case.gen["zx_pu"][k], case.gen["zr_pu"][k], sc.machine,
                        omega_s, notes)
        mname = m["model"] + (" as two-axis" if P[L.P_MODEL, k] == L.MODEL_TWOAXIS else "")
        used["machine"][mname] += 1
        runs[k].append(mname + (" saturated" if P[L.P_MSB, k] else ""))
        classical = m["model"] == "GENCLS"
        for role in ("exciter", "pss"):
            if classical and role in rec:
                notes.add(f"{rec[role]['model']} on a GENCLS machine", key)
                dropped[k].append(f"{rec[role]['model']} (GENCLS machine)")
        exc = rec.get("exciter")
        P[L.P_EXC, k] = L.EXC_NONE
        if exc is not None and not classical and sc.exciter != "none":
            _exciter(P, k, key, exc, notes, z)
            used["exciter"][exc["model"]] += 1
            runs[k].append(exc["model"])
        elif exc is not None and not classical:
            dropped[k].append(f"{exc['model']} (--exciter none)")
        pss = rec.get("pss")
        if pss_type == "pss1a":
            P[L.P_PSS, k] = L.PSS_NONE
            if pss is not None and not classical and P[L.P_EXC, k] != L.EXC_NONE:
                STABILISERS[pss["model"]](P, k, key, pss, notes, z)
                used["pss"][pss["model"]] += 1
                runs[k].append(pss["model"])
            elif pss is not None and not classical:
                dropped[k].append(f"{pss['model']} (no exciter)")
        elif pss_type == "pss4b":
            if P[L.P_EXC, k] == L.EXC_NONE:
                P[L.P_PSS, k] = L.PSS_NONE
            else:
                used["pss"]["PSS4B (dess settings)"] += 1
                runs[k].append("PSS4B (dess settings)")
        if pss is not None and not classical and pss_type != "pss1a":
            dropped[k].append(f"{pss['model']} (--pss {pss_type})")
        gov = rec.get("governor")
        P[L.P_GOV, k] = L.GOV_NONE
        if gov is not None and sc.governor:
            GOVERNORS[gov["model"]](P, k, key, gov, mb[k] / sb, notes)
            used["governor"][gov["model"]] += 1
            runs[k].append(gov["model"])
        elif gov is not None:
            dropped[k].append(f"{gov['model']} (--governor off)")
    out = notes.lines()
    n_pss = sum(1 for r in dyn.values() if "pss" in r)
    if n_pss and pss_type != "pss1a":
        out.append(f"{dyr_name}: {n_pss} stabiliser records (IEEEST, ST2CUT) not used (--pss {pss_type}; "
                   f"--pss pss1a uses them)")
    n_gov = sum(1 for r in dyn.values() if "governor" in r)
    if n_gov and not sc.governor:
        out.append(f"{dyr_name}: {n_gov} governor records not used (--governor uses them)")
    if sc.exciter == "dc1a":
        out.append("--exciter dc1a names the ieee39 DC1A data: a dyr case keeps its own exciters "
                   "(--exciter none removes them)")
    return {"H_s": H, "models": used, "runs": runs, "dropped": dropped, "ibr_only": ibr_only}, out


def summary_lines(gen_ids, runs, dropped, dyr_name: str) -> list[str]:
    """The startup lines of a dyr case: machines grouped by the models they run, then by the records they do not
    (bus:id lists, every machine named)."""
    def who(keys):
        return ", ".join(f"{b}:{m}" for b, m in keys)
    out = [f"detailed model from {dyr_name}, machines (bus:id) by the models they run:"]
    groups: dict = {}
    for key, r in zip(gen_ids, runs):
        groups.setdefault(" + ".join(r), []).append(key)
    out += [f"  {combo}: {who(keys)}" for combo, keys in groups.items()]
    off: dict = {}
    for key, d in zip(gen_ids, dropped):
        for what in d:
            off.setdefault(what, []).append(key)
    out += [f"  record not run, {what}: {who(keys)}" for what, keys in off.items()]
    return out


def _machine(P, k, key, m, z, zi, zx, zr, choice, omega_s, notes) -> float:
    """Machine rows of column k; returns H on the system base."""
    model = m["model"]
    if not m["H"] > 0:
        raise UsageError(f"dyr: {_name(key)} has H = {m['H']:g}: must be positive")
    if zr != 0:
        notes.add("armature resistance (raw ZSORCE R)", key)
    P[L.P_M, k] = 2.0 * m["H"] * zi / omega_s
    P[L.P_D, k] = m["D"] * zi / omega_s
    P[L.P_KAPPA, k] = 0.0
    if model == "GENCLS":
        x = zx * z
        if not x > 0:
            raise UsageError(f"dyr: GENCLS {_name(key)} has ZSORCE X = {zx:g} in the raw: must be positive")
        P[L.P_MODEL, k] = L.MODEL_GENCLS
        for r in (L.P_XD, L.P_XQ, L.P_XD1, L.P_XQ1, L.P_XD2, L.P_XQ2, L.P_XDI, L.P_XQI, L.P_XN):
            P[r, k] = x
        P[L.P_XL, k] = 0.0
        for r in (L.P_TD10, L.P_TQ10, L.P_TD20, L.P_TQ20):
            P[r, k] = 1.0                       # unused: the fluxes are frozen
        return m["H"] * zi
    xd, xq, xd1, xd2, xl = (m["Xd"] * z, m["Xq"] * z, m["Xd1"] * z, m["Xd2"] * z, m["Xl"] * z)
    if model == "GENROU":
        xq1, tq10 = m["Xq1"] * z, m["Tq10"]
    else:                                       # GENSAL: no q-axis transient circuit
        xq1, tq10 = xq, 1.0
    xq2 = xd2
    ok = (xl < xd2 < xd1 <= xd) and (xd2 < xq1 <= xq)
    if not ok:
        raise UsageError(f"dyr: {model} {_name(key)} must have Xl < X''d < X'd <= Xd and X''d < X'q <= Xq "
                         f"(Xd {m['Xd']:g}, Xq {m['Xq']:g}, X'd {m['Xd1']:g}, X''d {m['Xd2']:g}, Xl {m['Xl']:g})")
    for name in ("Td10", "Td20", "Tq20") + (("Tq10",) if model == "GENROU" else ()):
        if not m[name] > 0:
            raise UsageError(f"dyr: {model} {_name(key)} has {name} = {m[name]:g}: must be positive")
    sa, sb = _saturation(key, m, notes.dyr)
    if sb and choice == "twoaxis":
        notes.add("machine saturation (S10, S12) under --machine twoaxis", key)
        sa = sb = 0.0
    if sb and model == "GENSAL":
        notes.unchecked("GENSAL saturation (on psi''_d only, as PSS/E; no reference here: ANDES 2.0 has no GENSAL "
                        "and its GENROU saturates both axes)", key)
    P[L.P_MSA, k], P[L.P_MSB, k] = sa, sb
    P[L.P_GQD, k] = (xq - xl) / (xd - xl) if model == "GENROU" else 0.0
    P[L.P_SATD, k] = 1.0 if model == "GENSAL" else 0.0
    P[L.P_XD, k], P[L.P_XQ, k], P[L.P_XD1, k], P[L.P_XQ1, k] = xd, xq, xd1, xq1
    P[L.P_XD2, k], P[L.P_XQ2, k], P[L.P_XL, k] = xd2, xq2, xl
    P[L.P_TD10, k], P[L.P_TQ10, k], P[L.P_TD20, k], P[L.P_TQ20, k] = m["Td10"], tq10, m["Td20"], m["Tq20"]
    if choice == "twoaxis":
        P[L.P_MODEL, k] = L.MODEL_TWOAXIS
        xdi, xqi = xd1, xq1
    else:
        P[L.P_MODEL, k] = L.MODEL_GENROU
        P[L.P_GD1, k] = (xd2 - xl) / (xd1 - xl)
        P[L.P_GQ1, k] = (xq2 - xl) / (xq1 - xl)
        P[L.P_GD2, k] = (xd1 - xd2) / (xd1 - xl) ** 2
        P[L.P_GQ2, k] = (xq1 - xq2) / (xq1 - xl) ** 2
        xdi, xqi = xd2, xq2
    P[L.P_XDI, k], P[L.P_XQI, k] = xdi, xqi
    P[L.P_XN, k] = 2.0 / (1.0 / xdi + 1.0 / xqi)
    P[L.P_KAPPA, k] = 0.5 * (1.0 / xdi - 1.0 / xqi)
    return m["H"] * zi


def _where(key, rec, dyr: str) -> str:
    """``file:line: MODEL of machine 'id' at bus b`` for a message about one record."""
    return f"{dyr}:{rec.get('line', '?')}: {rec['model']} of {_name(key)}"


def _saturation(key, m, dyr: str) -> tuple[float, float]:
    """(A, B) of the machine's quadratic saturation from S10, S12 (module docstring); (0, 0) for none."""
    s10, s12 = m["S10"], m["S12"]
    if s10 < 0 or s12 < 0:
        raise UsageError(f"{_where(key, m, dyr)}: saturation S(1.0) = {s10:g}, S(1.2) = {s12:g}: must not be negative")
    if s10 == 0:
        return 0.0, 0.0
    if not 1.2 * s12 > s10:
        raise UsageError(f"{_where(key, m, dyr)}: saturation S(1.0) = {s10:g}, S(1.2) = {s12:g}: no quadratic "
                         f"saturation passes through them (needs 1.2 S(1.2) > S(1.0))")
    a, b = quad_saturation(1.0, s10, 1.2, s12)
    return float(a), float(b)


def _positive(key, model, e, *names):
    for nm in names:
        if not e[nm] > 0:
            raise UsageError(f"dyr: {model} of {_name(key)} has {nm} = {e[nm]:g}: dess needs it positive")


def _exciter(P, k, key, e, notes, z) -> None:
    model = e["model"]
    for r in (L.P_ESCALE, L.P_VILIM, L.P_KF, L.P_KE, L.P_TE, L.P_SATA, L.P_SATB, L.P_TR, L.P_VRSCALE):
        P[r, k] = 0.0
    P[L.P_TF, k] = 1.0
    P[L.P_VIMAX, k], P[L.P_VIMIN, k] = BIG, -BIG
    if model not in EXCITERS:
        raise UsageError(f"dyr: exciter {model} of {_name(key)} is not mapped to the detailed model")
    EXCITERS[model](P, k, key, e, notes, z)


def _dc1a(P, k, key, e, notes, z) -> None:
    """IEEEX1, IEEET1, ESDC2A -> EXC_DC1A."""
    model = e["model"]
    if model == "IEEET1":                       # IEEEX1 without its lead-lag
        e = {**e, "TB": 0.0, "TC": 0.0, "TF1": e["TF"], "VRMAX": e["VRMAX"] or 999.0}
    if model == "ESDC2A":                       # IEEEX1 with V_t-scaled regulator limits; VRMAX = 0: none (ANDES)
        where = _where(key, e, notes.dyr)
        for nm in ("TR", "TB", "TC"):
            if e[nm] < 0:
                raise UsageError(f"{where}: {nm} = {e[nm]:g}: must not be negative")
        if e["VRMAX"] == 0 or e["KE"] == 0:     # PSS/E computes both from the saturation data; ANDES does not
            notes.info("ESDC2A VRMAX = 0 read as no upper limit and KE = 0 as zero (as ANDES; PSS/E computes them "
                       "from SE2, E2 and the initial E_fd)", key)
        e = {**e, "VRMAX": e["VRMAX"] or 999.0}
        if e["VRMAX"] < e["VRMIN"]:
            raise UsageError(f"{where}: inverted limits VRMAX {e['VRMAX']:g} < VRMIN {e['VRMIN']:g}")
        P[L.P_VRSCALE, k] = 1.0
    _positive(key, model, e, "KA", "TA", "TE", "TF1")
    P[L.P_EXC, k] = L.EXC_DC1A
    P[L.P_TR, k], P[L.P_KA, k], P[L.P_TA, k], P[L.P_TB, k], P[L.P_TC, k] = e["TR"], e["KA"], e["TA"], e["TB"], e["TC"]
    P[L.P_VRMAX, k], P[L.P_VRMIN, k] = e["VRMAX"], e["VRMIN"]
    P[L.P_KE, k], P[L.P_TE, k], P[L.P_KF, k], P[L.P_TF, k] = e["KE"], e["TE"], e["KF"], e["TF1"]
    if e["SE1"] > 0 and e["SE2"] > 0 and e["E1"] > 0 and e["E2"] > 0 and e["E1"] != e["E2"]:
        P[L.P_SATA, k], P[L.P_SATB, k] = quad_saturation(e["E1"], e["SE1"], e["E2"], e["SE2"])
    elif e["SE1"] or e["SE2"]:
        notes.add(f"{model} saturation with one point at zero", key)


def _static(P, k, key, e, notes, z) -> None:
    """SEXS, EXST1, ESST1A -> EXC_STATIC."""
    model = e["model"]
    P[L.P_EXC, k] = L.EXC_STATIC
    if model == "SEXS":
        _positive(key, model, e, "K", "TE")
        P[L.P_TB, k], P[L.P_TC, k] = e["TB"], e["TATB"] * e["TB"]
        P[L.P_KA, k], P[L.P_TA, k] = e["K"], e["TE"]
        P[L.P_VRMIN, k] = P[L.P_EMIN, k] = e["EMIN"]
        P[L.P_VRMAX, k] = P[L.P_EMAX, k] = e["EMAX"]
        return
    _positive(key, model, e, "KA", "TA")
    P[L.P_TR, k], P[L.P_TB, k], P[L.P_TC, k] = e["TR"], e["TB"], e["TC"]
    P[L.P_KA, k], P[L.P_TA, k] = e["KA"], e["TA"]
    P[L.P_VILIM, k], P[L.P_VIMAX, k], P[L.P_VIMIN, k] = 1.0, e["VIMAX"], e["VIMIN"]
    P[L.P_ESCALE, k], P[L.P_EMAX, k], P[L.P_EMIN, k] = 1.0, e["VRMAX"], e["VRMIN"]
    if e["KF"] != 0:
        _positive(key, model, e, "TF")
        P[L.P_KF, k], P[L.P_TF, k] = e["KF"], e["TF"]
    if e["KC"] != 0:
        notes.add(f"{model} rectifier loading K_C", key)
    if model == "EXST1":
        P[L.P_VRMAX, k], P[L.P_VRMIN, k] = BIG, -BIG
        return
    P[L.P_VRMAX, k], P[L.P_VRMIN, k] = e["VAMAX"], e["VAMIN"]
    if e["TC1"] != e["TB1"]:
        notes.add("ESST1A second lead-lag (TC1 != TB1)", key)
    if e["KLR"] != 0:
        notes.add("ESST1A field current limiter (KLR)", key)
    if e["UEL"] not in (0, 1):
        notes.add("ESST1A under-excitation limiter input (UEL)", key)
    if e["VOS"] == 2:
        notes.add("ESST1A stabiliser at the output (VOS = 2)", key)


def _esst3a(P, k, key, e, notes, z) -> None:
    """ESST3A -> EXC_ESST3A (exciters.py). K_I and X_L act on the machine-base current I_sys z (z = S_b/M_B)."""
    where = _where(key, e, notes.dyr)
    for nm in ("KA", "KM", "TM"):
        if not e[nm] > 0:
            raise UsageError(f"{where}: {nm} = {e[nm]:g}: must be positive")
    for nm in ("TR", "TA", "TB", "TC"):
        if e[nm] < 0:
            raise UsageError(f"{where}: {nm} = {e[nm]:g}: must not be negative")
    for hi, lo in (("VIMAX", "VIMIN"), ("VRMAX", "VRMIN"), ("VMMAX", "VMMIN")):
        if e[hi] < e[lo]:
            raise UsageError(f"{where}: inverted limits {hi} {e[hi]:g} < {lo} {e[lo]:g}")
    P[L.P_EXC, k] = L.EXC_ESST3A
    P[L.P_TR, k], P[L.P_TB, k], P[L.P_TC, k] = e["TR"], e["TB"], e["TC"]
    P[L.P_KA, k], P[L.P_TA, k] = e["KA"], e["TA"]
    P[L.P_VRMAX, k], P[L.P_VRMIN, k] = e["VRMAX"], e["VRMIN"]
    P[L.P_VILIM, k], P[L.P_VIMAX, k], P[L.P_VIMIN, k] = 1.0, e["VIMAX"], e["VIMIN"]
    P[L.P_KM, k], P[L.P_TM, k], P[L.P_VMMAX, k], P[L.P_VMMIN, k] = e["KM"], e["TM"], e["VMMAX"], e["VMMIN"]
    P[L.P_KG, k], P[L.P_VGMAX, k] = e["KG"], e["VGMAX"]
    th = np.radians(e["THETAP"])
    P[L.P_KP3R, k], P[L.P_KP3I, k] = e["KP"] * np.cos(th), e["KP"] * np.sin(th)
    P[L.P_KI3, k], P[L.P_XL3, k], P[L.P_KC3, k], P[L.P_VBMAX, k] = e["KI"] * z, e["XL"] * z, e["KC"], e["VBMAX"]


EXCITERS = {"IEEEX1": _dc1a, "IEEET1": _dc1a, "ESDC2A": _dc1a, "SEXS": _static, "EXST1": _static, "ESST1A": _static,
            "ESST3A": _esst3a}                  # dyr model -> its mapping (registry by name)


def _ieeest(P, k, key, s, notes, z) -> None:
    if int(s["MODE"]) not in (1, 3):
        raise UsageError(f"dyr: IEEEST of {_name(key)} has MODE {int(s['MODE'])}: dess feeds a stabiliser the "
                         f"machine's speed deviation (MODE 1) or electrical power (MODE 3) only")
    P[L.P_PSSIN, k] = 0.0 if int(s["MODE"]) == 1 else 1.0
    P[L.P_PSSZ, k] = z
    if any(s[a] != 0 for a in ("A1", "A2", "A3", "A4", "A5", "A6")):
        notes.add("IEEEST filter A1..A6", key)
    if s["VCU"] != 0 or s["VCL"] != 0:
        notes.add("IEEEST output cut-off VCU/VCL", key)
    _positive(key, "IEEEST", s, "T6")
    P[L.P_PSS, k] = L.PSS_PSS1A
    P[L.P_KS, k] = s["KS"] * s["T5"] / s["T6"]
    P[L.P_TW, k] = s["T6"]
    P[L.P_T1, k], P[L.P_T2, k], P[L.P_T3, k], P[L.P_T4, k] = s["T1"], s["T2"], s["T3"], s["T4"]
    P[L.P_VSMAX, k], P[L.P_VSMIN, k] = s["LSMAX"], s["LSMIN"]


def _st2cut(P, k, key, s, notes, z) -> None:
    where = _where(key, s, notes.dyr)
    if int(s["MODE"]) not in (1, 3) or int(s["MODE2"]) != 0:
        raise UsageError(f"{where}: MODE {int(s['MODE'])}, MODE2 {int(s['MODE2'])}: dess feeds a stabiliser the "
                         f"machine's speed deviation (MODE 1) or electrical power (MODE 3) only, MODE2 0")
    P[L.P_PSSIN, k] = 0.0 if int(s["MODE"]) == 1 else 1.0
    P[L.P_PSSZ, k] = z
    if not s["T4"] > 0:
        raise UsageError(f"{where}: T4 = {s['T4']:g}: must be positive (the washout divides by it)")
    for nm in ("T1", "T3", "T5", "T6", "T7", "T8", "T9", "T10"):
        if s[nm] < 0:
            raise UsageError(f"{where}: {nm} = {s[nm]:g}: must not be negative")
    if s["LSMAX"] < s["LSMIN"]:
        raise UsageError(f"{where}: inverted limits LSMAX {s['LSMAX']:g} < LSMIN {s['LSMIN']:g}")
    if s["T3"] == 0:
        notes.add("ST2CUT with T3 = 0 (ANDES turns the washout into a lag)", key)
    if s["VCU"] != 0 or s["VCL"] != 0:
        notes.add("ST2CUT output cut-off VCU/VCL", key)
    P[L.P_PSS, k] = L.PSS_ST2CUT
    P[L.P_SK1, k], P[L.P_STL1, k], P[L.P_ST3, k], P[L.P_ST4, k] = s["K1"], s["T1"], s["T3"], s["T4"]
    P[L.P_ST5, k], P[L.P_ST6, k], P[L.P_ST7, k], P[L.P_ST8, k] = s["T5"], s["T6"], s["T7"], s["T8"]
    P[L.P_ST9, k], P[L.P_ST10, k] = s["T9"], s["T10"]
    P[L.P_VSMAX, k], P[L.P_VSMIN, k] = s["LSMAX"], s["LSMIN"]


STABILISERS = {"IEEEST": _ieeest, "ST2CUT": _st2cut}   # dyr model -> its mapping (registry by name)


def _tgov1(P, k, key, g, zi, notes) -> None:
    _positive(key, "TGOV1", g, "R", "T1", "T3")
    P[L.P_GOV, k] = L.GOV_TGOV1
    P[L.P_KGOV, k] = zi / g["R"]
    P[L.P_GT1, k], P[L.P_GT2, k], P[L.P_GT3, k] = g["T1"], g["T2"], g["T3"]
    P[L.P_GVMAX, k], P[L.P_GVMIN, k] = g["VMAX"] * zi, g["VMIN"] * zi
    P[L.P_GDT, k] = g["DT"] * zi


def _ieeeg1(P, k, key, g, zi, notes) -> None:
    where = _where(key, g, notes.dyr)
    if not g["T3"] > 0:
        raise UsageError(f"{where}: T3 = {g['T3']:g}: must be positive (the valve servo divides by it)")
    for nm in ("T1", "T2", "T4", "T5", "T6", "T7"):
        if g[nm] < 0:
            raise UsageError(f"{where}: {nm} = {g[nm]:g}: must not be negative")
    if g["UO"] < g["UC"] or g["PMAX"] < g["PMIN"]:
        raise UsageError(f"{where}: inverted limits (UO {g['UO']:g}, UC {g['UC']:g}, PMAX {g['PMAX']:g}, "
                         f"PMIN {g['PMIN']:g})")
    ks = [g[f"K{j}"] for j in range(1, 9)]
    total = sum(ks)
    if not total > 0:
        raise UsageError(f"{where}: K1..K8 sum to {total:g}: no turbine output")
    if g["JBUS"] != 0:
        notes.add("IEEEG1 second machine (JBUS, M)", key)
    if any(ks[1::2]):
        notes.add("IEEEG1 low-pressure outputs K2, K4, K6, K8 without a second machine (dropped, as ANDES)", key)
    if abs(total - 1.0) > 1e-9:
        notes.info(f"IEEEG1 K1..K8 sum to {total:g}: normalised to 1 (as ANDES)", key)
    P[L.P_GOV, k] = L.GOV_IEEEG1
    P[L.P_KGOV, k] = g["K"] * zi
    P[L.P_GT1, k], P[L.P_GT2, k], P[L.P_GT3, k] = g["T1"], g["T2"], g["T3"]
    P[L.P_GUO, k], P[L.P_GUC, k] = g["UO"] * zi, g["UC"] * zi
    P[L.P_GVMAX, k], P[L.P_GVMIN, k] = g["PMAX"] * zi, g["PMIN"] * zi
    P[L.P_GT4, k], P[L.P_GT5, k], P[L.P_GT6, k], P[L.P_GT7, k] = g["T4"], g["T5"], g["T6"], g["T7"]
    P[L.P_GK1, k], P[L.P_GK3, k], P[L.P_GK5, k], P[L.P_GK7, k] = (ks[0] / total, ks[2] / total, ks[4] / total,
                                                                  ks[6] / total)


def _psse_gov(fill):
    """A dyr_governors.py mapping called as the registry calls one (its messages name the record by _where)."""
    return lambda P, k, key, g, zi, notes: fill(P, k, _where(key, g, notes.dyr), g, zi)


GOVERNORS = {"TGOV1": _tgov1, "IEEEG1": _ieeeg1,  # dyr model -> its mapping (registry by name)
             **{m: _psse_gov(f) for m, f in PSSE_GOVERNORS.items()}}
