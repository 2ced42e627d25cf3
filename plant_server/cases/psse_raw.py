"""PSS/E raw power-flow data, versions 32 and 33, into a ``plant_server.case.Case``.

Read: case identification (SBASE, version), buses, loads, fixed shunts, generators, non-
transformer branches, two-winding transformers, switched shunts (held at BINIT). The other
sections (areas, zones, owners, inter-area transfers, multi-section line groupings, GNE,
induction machines, impedance correction tables) are skipped; a section dess cannot represent
when it holds data (dc lines, FACTS devices, three-winding transformers) is refused.

Conventions, as ANDES 2.0 reads the same files (``andes/io/psse.py``) so the two start from one
power flow:
* a load's constant-current and constant-admittance parts (IP, IQ, YP, YQ) are turned into
  constant power at the bus's voltage in the file (P = PL + IP V0 + YP V0^2, Q = QL + IQ V0 -
  YQ V0^2); dynamics then treat every load as constant impedance at the power-flow voltage.
* a generator is identified by (bus, machine id) - several machines on one bus are separate
  generators; machine id and branch circuit id are text without quotes or blanks.
* a two-winding transformer is a branch with tap WINDV1/WINDV2 (CW = 1; CW = 2 in kV over the
  bus base kV, CW = 3 times NOMV over the bus base kV) and shift ANG1 on the winding-1 side,
  impedance on the system base (CZ = 1) or the winding base SBASE1-2 (CZ = 2), magnetising
  admittance MAG1 + j MAG2 (CM = 1, system base) at the winding-1 bus; CZ = 3 / CM = 2 are refused.

Record layouts read (PSS/E Program Operation Manual, raw data format; the same in ANDES's and powsybl's
readers). The fields read sit at the same place in v32 and v33 (v33 only appends: bus NVHI..EVLO, load
INTRPT, transformer VECGRP); 0-based field numbers:
* bus:        I 0, 'NAME', BASKV 2, IDE 3, AREA, ZONE, OWNER, VM 7, VA 8
* load:       I 0, 'ID', STATUS 2, AREA, ZONE, PL 5, QL 6, IP 7, IQ 8, YP 9, YQ 10, OWNER, SCALE
* fixed shunt: I 0, 'ID', STATUS 2, GL 3, BL 4
* generator:  I 0, 'ID' 1, PG 2, QG 3, QT 4, QB 5, VS 6, IREG, MBASE 8, ZR 9, ZX 10, RT, XT, GTAP, STAT 14,
              RMPCT, PT 16, PB 17, O1, F1, ...
* branch:     I 0, J 1, 'CKT' 2, R 3, X 4, B 5, RATEA, RATEB, RATEC, GI 9, BI 10, GJ 11, BJ 12, ST 13, ...
* transformer line 1: I 0, J 1, K 2, 'CKT' 3, CW 4, CZ 5, CM 6, MAG1 7, MAG2 8, NMETR, 'NAME', STAT 11, ...;
  line 2: R1-2 0, X1-2 1, SBASE1-2 2; line 3: WINDV1 0, NOMV1 1, ANG1 2, ...; line 4: WINDV2 0, NOMV2 1
* switched shunt: I 0, MODSW, ADJM, STAT 3, VSWHI, VSWLO, SWREM, RMPCT, 'RMIDNT', BINIT 9, N1, B1, ...
  (ADJM and STAT are new in v32; a v31 record would have BINIT at 7, and v34/35 move it again: not read)
Every status field (load, fixed shunt, generator, branch, transformer, switched shunt) is honoured: 0 is out
of service.

Errors are one line naming the file and line (UsageError).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError
from dess.config.files import read_input_text
from plant_server.cases.base import Case
from plant_server.cases.psse_text import split_slash

VERSIONS = (32, 33)
# v32/v33 section order after the buses (the bus section comes first)
SECTIONS = ("bus", "load", "fshunt", "gen", "branch", "transf", "area", "twotermdc", "vscdc", "impedcorr",
            "mtdc", "msline", "zone", "interarea", "owner", "facts", "swshunt", "gne", "indmach")
REFUSED = {"twotermdc": "two-terminal dc lines", "vscdc": "VSC dc lines", "mtdc": "multi-terminal dc lines",
           "facts": "FACTS devices"}

_FIELD = re.compile(r"\s*('[^']*'|\"[^\"]*\"|[^,\s'\"]+)\s*,?")


class _Src:
    """The file's lines with their numbers; a cursor over them."""

    def __init__(self, text: str, path: str):
        self.lines = text.splitlines()
        self.path = path
        self.i = 0

    def where(self, n: int | None = None) -> str:
        return f"{self.path}:{self.i if n is None else n}"

    def next(self) -> tuple[int, str] | None:
        if self.i >= len(self.lines):
            return None
        self.i += 1
        return self.i, self.lines[self.i - 1]


def fields(line: str) -> list[str]:
    """The comma- or blank-separated fields of a record line (quotes kept off; '/' comments cut)."""
    body = split_slash(line)[0].strip()
    out = []
    pos = 0
    while pos < len(body):
        m = _FIELD.match(body, pos)
        if not m or m.end() == pos:
            break
        out.append(m.group(1))
        pos = m.end()
    return out


class _Rec:
    """One record's fields with typed access that reports the line on a bad value."""

    def __init__(self, toks: list[str], where: str, what: str):
        self.t, self.where, self.what = toks, where, what

    def _get(self, k: int, default):
        if k >= len(self.t):
            if default is None:
                raise UsageError(f"{self.where}: {self.what} record has {len(self.t)} fields, "
                                 f"field {k + 1} is missing")
            return default
        return self.t[k]

    def f(self, k: int, default=None) -> float:
        v = self._get(k, default)
        try:
            return float(v)
        except (TypeError, ValueError):
            raise UsageError(f"{self.where}: {self.what} field {k + 1} is not a number: {v!r}") from None

    def i(self, k: int, default=None) -> int:
        x = self.f(k, default)
        if x != int(x):
            raise UsageError(f"{self.where}: {self.what} field {k + 1} is not an integer: {self.t[k]!r}")
        return int(x)

    def s(self, k: int, default=None) -> str:
        return str(self._get(k, default)).strip("'\"").strip()


def _is_end(toks: list[str]) -> bool:
    return len(toks) >= 1 and toks[0] in ("0", "Q", "q") and (len(toks) == 1 or toks[0] == "0")


def parse_raw(text: str, path: str = "<raw>") -> dict:
    """The raw file as plain tables (lists of dicts); ``to_case`` makes the Case."""
    src = _Src(text, path)
    first = src.next()
    if first is None:
        raise UsageError(f"{path}: empty raw file")
    head = _Rec(fields(first[1]), src.where(), "case identification")
    rev = head.i(2, 33) if len(head.t) > 2 else 33
    if rev not in VERSIONS:
        raise UsageError(f"{path}:1: PSS/E raw version {rev} is not supported (versions "
                         f"{', '.join(map(str, VERSIONS))})")
    sbase = head.f(1)
    if sbase <= 0:
        raise UsageError(f"{path}:1: system base SBASE must be positive, got {sbase}")
    title = [src.next(), src.next()]
    if title[1] is None:
        raise UsageError(f"{path}: raw file ends in its heading")
    out = {"version": rev, "sbase": sbase, "title": title[0][1].strip(), "freq": head.f(5, 60.0)}
    sec = 0
    tables = {s: [] for s in SECTIONS}
    while True:
        nxt = src.next()
        if nxt is None:
            break
        n, line = nxt
        toks = fields(line)
        if not toks:
            continue
        if toks[0] in ("Q", "q"):
            break
        if toks[0] == "0" and len(toks) == 1:
            sec += 1
            if sec >= len(SECTIONS):
                break
            continue
        name = SECTIONS[sec] if sec < len(SECTIONS) else None
        where = f"{path}:{n}"
        if name == "transf":
            rec = _Rec(toks, where, "transformer")
            k = rec.i(2)
            nl = 4 if k == 0 else 5
            more = []
            for _ in range(nl - 1):
                m = src.next()
                if m is None:
                    raise UsageError(f"{where}: transformer record ends early (file ends)")
                more.append(fields(m[1]))
            if k != 0:
                raise UsageError(f"{where}: three-winding transformer {rec.i(0)}-{abs(rec.i(1))}-{abs(k)} "
                                 f"is not supported (two-winding only)")
            tables[name].append((n, toks, more))
        elif name in REFUSED:
            raise UsageError(f"{where}: {REFUSED[name]} are not supported")
        elif name in ("bus", "load", "fshunt", "gen", "branch", "swshunt"):
            tables[name].append((n, toks))
        # other sections: skipped (several are multi-line; their lines never start a section)
    out["tables"] = tables
    return out


def to_case(raw: dict, path: str, name: str | None = None):
    """The Case of a parsed raw file: buses, loads and shunts per bus, generators in file order,
    branches (lines, then transformers) with circuit ids."""
    sb, t = raw["sbase"], raw["tables"]
    buses, bpos = [], {}
    for n, toks in t["bus"]:
        r = _Rec(toks, f"{path}:{n}", "bus")
        b = r.i(0)
        if b in bpos:
            raise UsageError(f"{path}:{n}: bus {b} appears twice")
        bpos[b] = len(buses)
        buses.append({"bus": b, "kv": r.f(2, 0.0), "type": r.i(3, 1), "Vm": r.f(7, 1.0), "Va": r.f(8, 0.0)})
    if not buses:
        raise UsageError(f"{path}: no bus data")
    nb = len(buses)

    def bus_of(b, n, what):
        if b not in bpos:
            raise UsageError(f"{path}:{n}: {what} names bus {b}, which the bus data lacks")
        return bpos[b]

    Pd, Qd, Gs, Bs = (np.zeros(nb) for _ in range(4))
    for n, toks in t["load"]:
        r = _Rec(toks, f"{path}:{n}", "load")
        k = bus_of(r.i(0), n, "load")
        if r.i(2, 1) == 0:
            continue
        v0 = buses[k]["Vm"]
        Pd[k] += r.f(5) + r.f(7, 0.0) * v0 + r.f(9, 0.0) * v0 ** 2
        Qd[k] += r.f(6) + r.f(8, 0.0) * v0 - r.f(10, 0.0) * v0 ** 2
    for n, toks in t["fshunt"]:
        r = _Rec(toks, f"{path}:{n}", "fixed shunt")
        k = bus_of(r.i(0), n, "fixed shunt")
        if r.i(2, 1):
            Gs[k] += r.f(3)
            Bs[k] += r.f(4)
    for n, toks in t["swshunt"]:
        # v32 and v33 alike: I, MODSW, ADJM, STAT, VSWHI, VSWLO, SWREM, RMPCT, 'RMIDNT', BINIT, N1, B1, ...
        # (PSS/E POM; ADJM and STAT came in v32: the v31 record, I, MODSW, VSWHI, ..., has BINIT 8th)
        r = _Rec(toks, f"{path}:{n}", "switched shunt")
        k = bus_of(r.i(0), n, "switched shunt")
        if r.i(3, 1):
            Bs[k] += r.f(9)

    gens, gid = [], set()
    for n, toks in t["gen"]:
        r = _Rec(toks, f"{path}:{n}", "generator")
        b = r.i(0)
        bus_of(b, n, "generator")
        mid = r.s(1)
        if (b, mid) in gid:
            raise UsageError(f"{path}:{n}: machine {mid!r} at bus {b} appears twice")
        if r.i(14, 1) == 0:
            continue                          # out of service: not a generator of the case
        gid.add((b, mid))
        mbase = r.f(8, sb) or sb
        gens.append({"bus": b, "id": mid, "Pg": r.f(2), "Qg": r.f(3), "Qmax": r.f(4, 9999.0), "Qmin": r.f(5, -9999.0),
                     "Vg": r.f(6, 1.0), "mbase": mbase, "zr": r.f(9, 0.0), "zx": r.f(10, 0.0), "line": n,
                     "Pmax": r.f(16, 9999.0), "Pmin": r.f(17, -9999.0)})
    if not gens:
        raise UsageError(f"{path}: no generator in service")

    br = {k: [] for k in ("fbus", "tbus", "r_pu", "x_pu", "b_pu", "ratio", "angle_deg", "status")}
    ckts, seen = [], {}

    def add_branch(n, f, to, ckt, r_, x_, b_, ratio, ang, st):
        key = (min(f, to), max(f, to), ckt)
        if key in seen:
            raise UsageError(f"{path}:{n}: branch {f}-{to} circuit {ckt!r} appears twice (line {seen[key]})")
        seen[key] = n
        if r_ == 0 and x_ == 0:
            raise UsageError(f"{path}:{n}: branch {f}-{to}:{ckt} has zero impedance")
        for k, v in zip(br, (f, to, r_, x_, b_, ratio, ang, st)):
            br[k].append(v)
        ckts.append(ckt)

    for n, toks in t["branch"]:
        r = _Rec(toks, f"{path}:{n}", "branch")
        f, to = r.i(0), abs(r.i(1))
        kf, kt = bus_of(f, n, "branch"), bus_of(to, n, "branch")
        # line shunts GI+jBI, GJ+jBJ (system base) at their ends
        for k, (g, b) in ((kf, (r.f(9, 0.0), r.f(10, 0.0))), (kt, (r.f(11, 0.0), r.f(12, 0.0)))):
            if r.i(13, 1):
                Gs[k] += g * sb
                Bs[k] += b * sb
        add_branch(n, f, to, r.s(2), r.f(3), r.f(4), r.f(5), 0.0, 0.0, r.i(13, 1))
    for n, l1, more in t["transf"]:
        w = f"{path}:{n}"
        r1 = _Rec(l1, w, "transformer")
        r2 = _Rec(more[0], f"{path}:{n + 1}", "transformer impedance")
        r3 = _Rec(more[1], f"{path}:{n + 2}", "transformer winding 1")
        r4 = _Rec(more[2], f"{path}:{n + 3}", "transformer winding 2")
        f, to = r1.i(0), abs(r1.i(1))
        kf, kt = bus_of(f, n, "transformer"), bus_of(to, n, "transformer")
        ckt, cw, cz, cm, st = r1.s(3), r1.i(4, 1), r1.i(5, 1), r1.i(6, 1), r1.i(11, 1)
        if cz not in (1, 2) or cm != 1:
            raise UsageError(f"{w}: transformer {f}-{to}:{ckt} with CZ={cz}, CM={cm} is not supported "
                             f"(CZ 1 or 2, CM 1)")
        R, X = r2.f(0), r2.f(1)
        if cz == 2:
            s12 = r2.f(2, sb) or sb
            R, X = R * sb / s12, X * sb / s12
        w1, nom1, ang = r3.f(0, 1.0), r3.f(1, 0.0), r3.f(2, 0.0)
        w2, nom2 = r4.f(0, 1.0), r4.f(1, 0.0)
        kv1, kv2 = buses[kf]["kv"], buses[kt]["kv"]
        if cw == 2:
            t1, t2 = (w1 / kv1 if kv1 else w1), (w2 / kv2 if kv2 else w2)
        elif cw == 3:
            t1 = w1 * ((nom1 / kv1) if nom1 and kv1 else 1.0)
            t2 = w2 * ((nom2 / kv2) if nom2 and kv2 else 1.0)
        elif cw == 1:
            t1, t2 = w1, w2
        else:
            raise UsageError(f"{w}: transformer winding code CW={cw} is not one of 1, 2, 3")
        t1, t2 = (t1 or 1.0), (t2 or 1.0)
        if st:
            Gs[kf] += r1.f(7, 0.0) * sb
            Bs[kf] += r1.f(8, 0.0) * sb
        # winding 2's ratio moved to side 1: tap t1/t2, impedance referred through t2^2
        add_branch(n, f, to, ckt, R * t2 ** 2, X * t2 ** 2, 0.0, t1 / t2, ang, 1 if st else 0)

    bus_cols = {
        "bus": np.array([b["bus"] for b in buses], float),
        "type": np.array([b["type"] for b in buses], float),
        "Pd_MW": Pd, "Qd_MVAr": Qd, "Gs_MW": Gs, "Bs_MVAr": Bs,
        "Vm_pu": np.array([b["Vm"] for b in buses]), "Va_deg": np.array([b["Va"] for b in buses]),
        "baseKV": np.array([b["kv"] for b in buses]),
    }
    # bus types: a bus with generators in service is PV (or the slack), else PQ; type 4 isolated
    has_gen = {g["bus"] for g in gens}
    ty = bus_cols["type"]
    slack = [i for i, b in enumerate(buses) if b["type"] == 3]
    if len(slack) != 1:
        raise UsageError(f"{path}: the case needs exactly one swing bus (type 3), it has {len(slack)}")
    if buses[slack[0]]["bus"] not in has_gen:
        raise UsageError(f"{path}: swing bus {buses[slack[0]]['bus']} has no generator in service")
    for i, b in enumerate(buses):
        if b["type"] == 2 and b["bus"] not in has_gen:
            ty[i] = 1
        elif b["type"] == 1 and b["bus"] in has_gen:
            ty[i] = 2
    if np.any(ty == 4):
        raise UsageError(f"{path}: isolated buses (type 4) are not supported: "
                         f"{', '.join(str(b['bus']) for b, x in zip(buses, ty) if x == 4)}")
    # generator voltage set point: PSS/E VS is the regulated bus's; a bus's first machine sets it
    gen_cols = {
        "bus": np.array([g["bus"] for g in gens], float),
        "Pg_MW": np.array([g["Pg"] for g in gens]), "Qg_MVAr": np.array([g["Qg"] for g in gens]),
        "Vg_pu": np.array([next(h["Vg"] for h in gens if h["bus"] == g["bus"]) for g in gens]),
        "mBase_MVA": np.array([g["mbase"] for g in gens]),
        "Pmax_MW": np.array([g["Pmax"] for g in gens]), "Pmin_MW": np.array([g["Pmin"] for g in gens]),
        "Qmax_MVAr": np.array([g["Qmax"] for g in gens]), "Qmin_MVAr": np.array([g["Qmin"] for g in gens]),
        "zr_pu": np.array([g["zr"] for g in gens]), "zx_pu": np.array([g["zx"] for g in gens]),
        "line": np.array([g["line"] for g in gens], float),
    }
    branch_cols = {k: np.array(v, float) for k, v in br.items()}
    return Case(base_mva=sb, bus=bus_cols, gen=gen_cols, branch=branch_cols, mach={},
                name=name or Path(path).stem, machine_ids=tuple((g["bus"], g["id"]) for g in gens),
                circuits=tuple(ckts), notes=())


def read_raw(path):
    p = Path(path)
    text = read_input_text(p, "raw file")
    return to_case(parse_raw(text, str(p)), str(p))
