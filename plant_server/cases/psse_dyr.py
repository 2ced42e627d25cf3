"""PSS/E dynamic data (.dyr): the records dess models, by machine, in a neutral structure.

A record is ``IBUS 'MODEL' ID con1 con2 ... /``: it ends with '/' and may span lines; the rest
of the line after the '/' is a comment (as PSS/E reads it: one record per '/'-ended line group). The result, stable for the
plants that map it (classical: ``plant_server.cases.dynamics``; detailed: plant_server.detailed):

    dyn[(bus, machine_id)] = {
        "machine":  {"model": "GENROU", "line": 12, "Td10": ..., "Td20": ..., ..., "S12": ...},
        "exciter":  {"model": "IEEEX1", "TR": ..., ...},
        "pss":      {"model": "IEEEST", "MODE": ..., "BUSR": ..., "A1": ..., ...},
        "governor": {"model": "TGOV1", "R": ..., ...},
    }

("line": the record's first line in the file, for messages about it). bus is the int bus number, machine_id the PSS/E machine id as text without quotes or blanks
("1", "G1"); a role is absent when the file has no record of it for that machine. Parameter
names are PSS/E's CON/ICON names in PSS/E order (as the PSS/E model library lists them; the
ANDES spelling for the machine constants: Td10 = T'do, Td20 = T''do, Xd1 = X'd, Xd2 = X''d,
S10 = S(1.0), S12 = S(1.2)); values are floats (ICONs too), in pu on the MACHINE base (MBASE of
the raw generator record) and seconds, as in the file. Nothing is converted here.

Records of other models are counted in ``unsupported`` (model -> number of records) and listed per
machine in ``dyn[key]["dropped"]`` (model names, file order): the caller warns once or refuses them
(``--strict``). Disturbance records ANDES accepts in a dyr (Toggle,
Fault) are counted in ``ignored``: events come from the scenario.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import read_input_text
from plant_server.cases.psse_text import split_slash

# model -> (role, parameter names in file order)
MODELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "GENCLS": ("machine", ("H", "D")),
    "GENROU": ("machine", ("Td10", "Td20", "Tq10", "Tq20", "H", "D", "Xd", "Xq", "Xd1", "Xq1", "Xd2", "Xl",
                           "S10", "S12")),
    "GENSAL": ("machine", ("Td10", "Td20", "Tq20", "H", "D", "Xd", "Xq", "Xd1", "Xd2", "Xl", "S10", "S12")),
    "SEXS": ("exciter", ("TATB", "TB", "K", "TE", "EMIN", "EMAX")),
    "EXST1": ("exciter", ("TR", "VIMAX", "VIMIN", "TC", "TB", "KA", "TA", "VRMAX", "VRMIN", "KC", "KF", "TF")),
    # PSS/E order (ICONs UEL, VOS first); ANDES 2.0's psse-dyr.yaml lists TB before TC, TB1 before TC1
    "ESST1A": ("exciter", ("UEL", "VOS", "TR", "VIMAX", "VIMIN", "TC", "TB", "TC1", "TB1", "KA", "TA", "VAMAX",
                           "VAMIN", "VRMAX", "VRMIN", "KC", "KF", "TF", "KLR", "ILR")),
    "ESST3A": ("exciter", ("TR", "VIMAX", "VIMIN", "KM", "TC", "TB", "KA", "TA", "VRMAX", "VRMIN", "KG", "KP", "KI",
                           "VBMAX", "KC", "XL", "VGMAX", "THETAP", "TM", "VMMAX", "VMMIN")),
    "IEEEX1": ("exciter", ("TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF1", "SWITCH",
                           "E1", "SE1", "E2", "SE2")),
    "ESDC2A": ("exciter", ("TR", "KA", "TA", "TB", "TC", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF1", "SWITCH",
                           "E1", "SE1", "E2", "SE2")),
    "IEEET1": ("exciter", ("TR", "KA", "TA", "VRMAX", "VRMIN", "KE", "TE", "KF", "TF", "SWITCH",
                           "E1", "SE1", "E2", "SE2")),
    "IEEEST": ("pss", ("MODE", "BUSR", "A1", "A2", "A3", "A4", "A5", "A6", "T1", "T2", "T3", "T4", "T5", "T6",
                       "KS", "LSMAX", "LSMIN", "VCU", "VCL")),
    "ST2CUT": ("pss", ("MODE", "BUSR", "MODE2", "BUSR2", "K1", "K2", "T1", "T2", "T3", "T4", "T5", "T6", "T7", "T8",
                       "T9", "T10", "LSMAX", "LSMIN", "VCU", "VCL")),
    "TGOV1": ("governor", ("R", "T1", "VMAX", "VMIN", "T2", "T3", "DT")),
    "IEEEG1": ("governor", ("JBUS", "M", "K", "T1", "T2", "T3", "UO", "UC", "PMAX", "PMIN", "T4", "K1", "K2", "T5",
                            "K3", "K4", "T6", "K5", "K6", "T7", "K7", "K8")),
    "IEESGO": ("governor", ("T1", "T2", "T3", "T4", "T5", "T6", "K1", "K2", "K3", "PMAX", "PMIN")),
    "HYGOV": ("governor", ("R", "r", "Tr", "Tf", "Tg", "VELM", "GMAX", "GMIN", "TW", "At", "Dturb", "qNL")),
    "GAST": ("governor", ("R", "T1", "T2", "T3", "AT", "KT", "VMAX", "VMIN", "Dturb")),
    # WECC generic renewable models (plant_server/detailed/renewables.py; ibr branch), ANDES 2.0 psse-dyr.yaml order
    "REGCA1": ("converter", ("Lvplsw", "Tg", "Rrpwr", "Brkpt", "Zerox", "Lvpl1", "Volim", "Lvpnt1", "Lvpnt0",
                             "Iolim", "Tfltr", "Khv", "Iqrmax", "Iqrmin", "Accel")),
    "REECA1": ("electrical", ("BUSR", "PFFLAG", "VFLAG", "QFLAG", "PFLAG", "PQFLAG", "Vdip", "Vup", "Trv", "dbd1",
                              "dbd2", "Kqv", "Iqh1", "Iql1", "Vref0", "Iqfrz", "Thld", "Thld2", "Tp", "QMax", "QMin",
                              "VMAX", "VMIN", "Kqp", "Kqi", "Kvp", "Kvi", "Vbias", "Tiq", "dPmax", "dPmin", "PMAX",
                              "PMIN", "Imax", "Tpord", "Vq1", "Iq1", "Vq2", "Iq2", "Vq3", "Iq3", "Vq4", "Iq4",
                              "Vp1", "Ip1", "Vp2", "Ip2", "Vp3", "Ip3", "Vp4", "Ip4")),
    # its plant controller (plant_server/detailed/plant_control.py); ICONs BUSR, BUS1, BUS2, CKTID (quoted or not),
    # VCFlag, RefFlag, Fflag, then the CONs, as PSS/E and ANDES 2.0's psse-dyr.yaml
    "REPCA1": ("plant", ("BUSR", "BUS1", "BUS2", "CKTID", "VCFlag", "RefFlag", "Fflag", "Tfltr", "Kp", "Ki", "Tft",
                         "Tfv", "Vfrz", "Rc", "Xc", "Kc", "emax", "emin", "dbd1", "dbd2", "Qmax", "Qmin", "Kpg", "Kig",
                         "Tp", "fdbd1", "fdbd2", "femax", "femin", "Pmax", "Pmin", "Tg", "Ddn", "Dup")),
}
# models that no reference here can check (ANDES 2.0, the independent check, has none): never guessed, dropped
# with a warning, refused under --strict with this said
NO_REFERENCE = {"IEEET2": "ANDES 2.0 has no IEEET2", "STAB2A": "ANDES 2.0 has no STAB2A",
                "SCRX": "ANDES 2.0 reads SCRX as a SEXS with default data"}
DISTURBANCES = ("TOGGLE", "FAULT")     # ANDES's event records in a dyr: ignored
ROLES = ("machine", "exciter", "pss", "governor", "converter", "electrical", "plant")

_TOKEN = re.compile(r"'[^']*'|\"[^\"]*\"|[^\s,']+")


@dataclass
class DyrData:
    path: str
    dyn: dict = field(default_factory=dict)          # (bus, mid) -> {role: {"model": ..., params}}
    lines: dict = field(default_factory=dict)        # (bus, mid) -> first line number naming it
    unsupported: dict = field(default_factory=dict)  # model -> count
    ignored: dict = field(default_factory=dict)      # disturbance model -> count

    def unsupported_text(self) -> str:
        """``MODEL (count), ...`` of the records dess does not model, and why where no reference is available."""
        what = ", ".join(f"{m} ({n})" for m, n in sorted(self.unsupported.items()))
        why = [f"{m}: {NO_REFERENCE[m]}" for m in sorted(self.unsupported) if m in NO_REFERENCE]
        return what + (f" (no reference is available to check them, so dess does not guess them; {'; '.join(why)})"
                       if why else "")

    def notes(self) -> list[str]:
        out = []
        if self.unsupported:
            out.append(f"{Path(self.path).name}: records dess does not model, ignored: {self.unsupported_text()}")
        if self.ignored:
            what = ", ".join(f"{m} ({n})" for m, n in sorted(self.ignored.items()))
            out.append(f"{Path(self.path).name}: disturbance records ignored (events come from the scenario): {what}")
        return out


def _records(text: str):
    """(first line number, tokens, ended with '/') of each record."""
    toks: list[str] = []
    start = None
    for n, line in enumerate(text.splitlines(), 1):
        body, slash, _comment = split_slash(line)
        words = _TOKEN.findall(body)
        if words and start is None:
            start = n
        toks += words
        if slash and toks:
            yield start, toks, True
            toks, start = [], None
    if toks:
        yield start, toks, False      # a last record without its '/': the caller reports it


def _unquote(t: str) -> str:
    return t.strip("'\"").strip()


def parse_dyr(text: str, path: str = "<dyr>") -> DyrData:
    out = DyrData(path=str(path))
    for ln, toks, ended in _records(text):
        where = f"{path}:{ln}"
        if not ended:
            raise UsageError(f"{where}: record without its closing '/'")
        if len(toks) < 2:
            raise UsageError(f"{where}: a dyr record is BUS 'MODEL' ID values... /, got {' '.join(toks)!r}")
        model = _unquote(toks[1]).upper()
        if model in DISTURBANCES:
            out.ignored[model] = out.ignored.get(model, 0) + 1
            continue
        try:
            bus = int(toks[0])
        except ValueError:
            raise UsageError(f"{where}: bus number expected, got {toks[0]!r}") from None
        if len(toks) < 3:
            raise UsageError(f"{where}: {model} record without a machine id")
        mid = _unquote(toks[2])
        if model not in MODELS:
            out.unsupported[model] = out.unsupported.get(model, 0) + 1
            out.dyn.setdefault((bus, mid), {}).setdefault("dropped", []).append(model)
            continue
        role, names = MODELS[model]
        vals = toks[3:]
        if len(vals) != len(names):
            raise UsageError(f"{where}: {model} has {len(names)} parameters ({', '.join(names)}), "
                             f"got {len(vals)}")
        try:
            nums = [float(_unquote(v).replace("D", "E").replace("d", "e")) for v in vals]   # '1' (a CKTID) is 1
        except ValueError:
            bad = next(v for v in vals if not _is_number(_unquote(v)))
            raise UsageError(f"{where}: {model} parameter is not a number: {bad!r}") from None
        key = (bus, mid)
        entry = out.dyn.setdefault(key, {})
        out.lines.setdefault(key, ln)
        if role in entry:
            raise UsageError(f"{where}: machine {mid!r} at bus {bus} has a second {role} record "
                             f"({model} after {entry[role]['model']})")
        entry[role] = {"model": model, "line": ln, **dict(zip(names, nums))}
    return out


def _is_number(v: str) -> bool:
    try:
        float(v.replace("D", "E").replace("d", "e"))
        return True
    except ValueError:
        return False


def read_dyr(path) -> DyrData:
    p = Path(path)
    text = read_input_text(p, "dyr file")
    return parse_dyr(text, str(p))


def check_against(dd: DyrData, gen_ids) -> None:
    """UsageError (one line) if the dyr names a machine the raw lacks."""
    have = {(int(b), str(m)) for b, m in gen_ids}
    buses = {b for b, _ in have}
    for key, ln in sorted(dd.lines.items(), key=lambda kv: kv[1]):
        if key not in have:
            bus, mid = key
            if bus not in buses:
                raise UsageError(f"{dd.path}:{ln}: bus {bus} has no generator in the raw case")
            ids = ", ".join(sorted(m for b, m in have if b == bus))
            raise UsageError(f"{dd.path}:{ln}: no machine {mid!r} at bus {bus} in the raw case (it has {ids})")
