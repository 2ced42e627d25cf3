"""MATPOWER case files (.m, case format version 2): baseMVA, bus, gen and branch matrices.

A small reader of its own rather than matpowercaseframes: dess needs four assignments of
numeric matrices (``mpc.baseMVA = ...;``, ``mpc.bus = [ ... ];``), and this keeps the runtime
free of another dependency and lets every error name the file and line. Comments (``%``),
``;`` / newline row ends and ``...`` continuations are MATPOWER's syntax; anything else in the
file (gencost, bus names, functions of a case) is skipped.

A MATPOWER case carries no machine dynamics: it gives the power flow (and topology); a dynamic
run needs a PSS/E .raw with its .dyr. Generators out of service are dropped; a PV bus left
without a generator in service is PQ, as MATPOWER's runpf does. Machines are identified as
(bus, k) with k = 1, 2, ... the generator's rank on its bus in file order.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from dess.config.errors import UsageError
from dess.config.files import read_input_text
from plant_server.cases.base import Case

_ASSIGN = re.compile(r"^\s*mpc\.(\w+)\s*=\s*(.*)$")
NEEDED = {"bus": 13, "gen": 10, "branch": 11}     # minimum columns (version 2)


def _strip(line: str) -> str:
    """The line without its % comment (MATPOWER case data have no '%' inside strings)."""
    q = False
    for i, ch in enumerate(line):
        if ch == "'":
            q = not q
        elif ch == "%" and not q:
            return line[:i]
    return line


def parse_m(text: str, path: str = "<m>") -> dict:
    """{'baseMVA': float, 'version': str, 'bus'|'gen'|'branch': (array, first line)}."""
    lines = text.splitlines()
    out: dict = {}
    i = 0
    while i < len(lines):
        m = _ASSIGN.match(_strip(lines[i]))
        i += 1
        if not m:
            continue
        key, rest = m.group(1), m.group(2).strip()
        if key == "baseMVA":
            try:
                out["baseMVA"] = float(rest.rstrip(";").strip())
            except ValueError:
                raise UsageError(f"{path}:{i}: mpc.baseMVA is not a number: {rest!r}") from None
        elif key == "version":
            out["version"] = rest.rstrip(";").strip().strip("'\"")
        elif key in NEEDED:
            if not rest.startswith("["):
                raise UsageError(f"{path}:{i}: mpc.{key} must be a matrix [ ... ]")
            start = i
            body = rest[1:]
            rows, row_lines = [], []
            ln = i
            while True:
                end = body.find("]")
                chunk = body if end < 0 else body[:end]
                for part in chunk.replace("...", " ").split(";"):
                    vals = part.replace(",", " ").split()
                    if vals:
                        try:
                            rows.append([float(v) for v in vals])
                        except ValueError:
                            bad = next(v for v in vals if not _num(v))
                            raise UsageError(f"{path}:{ln}: mpc.{key} value is not a number: {bad!r}") from None
                        row_lines.append(ln)
                if end >= 0:
                    break
                if i >= len(lines):
                    raise UsageError(f"{path}:{start}: mpc.{key} matrix is not closed with ']'")
                body = _strip(lines[i])
                i += 1
                ln = i
            width = NEEDED[key]
            for r, rl in zip(rows, row_lines):
                if len(r) < width:
                    raise UsageError(f"{path}:{rl}: mpc.{key} row has {len(r)} columns, needs at least {width}")
            n = max(len(r) for r in rows) if rows else width
            arr = np.array([r + [0.0] * (n - len(r)) for r in rows], float).reshape(-1, n)
            out[key] = (arr, start)
    for key in ("baseMVA", *NEEDED):
        if key not in out:
            raise UsageError(f"{path}: no mpc.{key} in the file")
    if out.get("version", "2") != "2":
        raise UsageError(f"{path}: MATPOWER case format version {out['version']} is not supported (version 2)")
    return out


def _num(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def to_case(mpc: dict, path: str):
    bus, bl = mpc["bus"]
    gen, gl = mpc["gen"]
    br, brl = mpc["branch"]
    ids = bus[:, 0].astype(int)
    known = set(ids.tolist())
    if len(known) != len(ids):
        raise UsageError(f"{path}:{bl}: a bus number appears twice in mpc.bus")
    for k, b in enumerate(gen[:, 0].astype(int)):
        if b not in known:
            raise UsageError(f"{path}:{gl}: generator {k + 1} names bus {b}, which mpc.bus lacks")
    for k, (f, t) in enumerate(br[:, :2].astype(int)):
        if f not in known or t not in known:
            raise UsageError(f"{path}:{brl}: branch {k + 1} ({f}-{t}) names a bus mpc.bus lacks")
    on = gen[:, 7] > 0
    gen = gen[on]
    if len(gen) == 0:
        raise UsageError(f"{path}: no generator in service")
    ty = bus[:, 1].copy()
    has_gen = set(gen[:, 0].astype(int).tolist())
    for i, b in enumerate(ids):
        if ty[i] == 2 and b not in has_gen:
            ty[i] = 1
    if np.sum(ty == 3) != 1:
        raise UsageError(f"{path}: the case needs exactly one reference bus (type 3), it has {int(np.sum(ty == 3))}")
    if np.any(ty == 4):
        raise UsageError(f"{path}: isolated buses (type 4) are not supported")
    gb = gen[:, 0].astype(int)
    first_vg = {}
    for b, v in zip(gb, gen[:, 5]):
        first_vg.setdefault(int(b), v)
    rank: dict = {}
    mids = []
    for b in gb:
        rank[b] = rank.get(b, 0) + 1
        mids.append((int(b), str(rank[b])))
    # circuits: the k-th branch between the same two buses is circuit k
    seen: dict = {}
    ckts = []
    for f, t in br[:, :2].astype(int):
        key = (min(f, t), max(f, t))
        seen[key] = seen.get(key, 0) + 1
        ckts.append(str(seen[key]))
    return Case(
        base_mva=float(mpc["baseMVA"]),
        bus={"bus": bus[:, 0], "type": ty, "Pd_MW": bus[:, 2], "Qd_MVAr": bus[:, 3], "Gs_MW": bus[:, 4],
             "Bs_MVAr": bus[:, 5], "Vm_pu": bus[:, 7], "Va_deg": bus[:, 8], "baseKV": bus[:, 9]},
        gen={"bus": gen[:, 0], "Pg_MW": gen[:, 1], "Qg_MVAr": gen[:, 2], "Qmax_MVAr": gen[:, 3],
             "Qmin_MVAr": gen[:, 4], "Vg_pu": np.array([first_vg[int(b)] for b in gb]),
             "mBase_MVA": np.where(gen[:, 6] > 0, gen[:, 6], mpc["baseMVA"]), "Pmax_MW": gen[:, 8],
             "Pmin_MW": gen[:, 9]},
        branch={"fbus": br[:, 0], "tbus": br[:, 1], "r_pu": br[:, 2], "x_pu": br[:, 3], "b_pu": br[:, 4],
                "ratio": br[:, 8], "angle_deg": br[:, 9], "status": br[:, 10]},
        mach={}, name=Path(path).stem, machine_ids=tuple(mids), circuits=tuple(ckts),
        notes=(f"{Path(path).name}: MATPOWER case, power flow data only (no machine dynamics)",))


def read_m(path):
    p = Path(path)
    text = read_input_text(p, "MATPOWER file")
    return to_case(parse_m(text, str(p)), str(p))
