"""The case structure every reader fills (``plant_server.case`` re-exports it): network columns,
machine table, identities of generators and branches, dynamic data. It imports nothing of the
readers or the power flow, so they can all use it."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dess.config.errors import UsageError


@dataclass(frozen=True)
class Case:
    """A power-flow case plus classical machine data, in pu on ``base_mva``."""
    base_mva: float
    bus: dict[str, np.ndarray]       # columns as case39_bus.csv (the readers fill the same names)
    gen: dict[str, np.ndarray]       # columns as case39_gen.csv (+ mBase_MVA, zr_pu, zx_pu from a raw)
    branch: dict[str, np.ndarray]    # columns as case39_branch.csv
    mach: dict[str, np.ndarray]      # classical machine table (xdp_pu, H_s[, D_pu]) in gen order; {}: none
    name: str = "ieee39"             # the case's name in summaries and JSON
    # generators as PSS/E identifies them, (bus, machine id), in gen order; None: (bus, "1") each
    machine_ids: tuple | None = None
    # circuit id of each branch (PSS/E CKT), in branch order; None: numbered per bus pair
    circuits: tuple | None = None
    # dynamic data by (bus, machine id) (plant_server.cases.psse_dyr); {} when the case has none
    dyn: dict = field(default_factory=dict)
    notes: tuple = ()                # what the readers said about the case (summary / warnings)

    @property
    def gen_ids(self) -> list[tuple[int, str]]:
        """(bus, machine id) of each generator, in gen order (agent i = gen_ids[i - 1])."""
        if self.machine_ids is not None:
            return [(int(b), str(m)) for b, m in self.machine_ids]
        return [(int(b), "1") for b in self.gen_buses]

    @property
    def branch_ckts(self) -> list[str]:
        """Circuit id of each branch: the file's, else the k-th branch between the same two
        buses is circuit "k" (as MATPOWER numbers parallel branches)."""
        if self.circuits is not None:
            return [str(c) for c in self.circuits]
        seen: dict = {}
        out = []
        for f, t in zip(self.branch["fbus"].astype(int), self.branch["tbus"].astype(int)):
            key = (min(f, t), max(f, t))
            seen[key] = seen.get(key, 0) + 1
            out.append(str(seen[key]))
        return out

    @property
    def bus_ids(self) -> np.ndarray:
        return self.bus["bus"].astype(int)

    @property
    def gen_buses(self) -> np.ndarray:
        return self.gen["bus"].astype(int)

    @property
    def n_bus(self) -> int:
        return len(self.bus["bus"])

    @property
    def n_gen(self) -> int:
        return len(self.gen["bus"])

    def bus_index(self, bus: int) -> int:
        idx = np.nonzero(self.bus_ids == int(bus))[0]
        if len(idx) == 0:
            raise UsageError(f"unknown bus {bus} (case {self.name} has {self.n_bus} buses, "
                             f"{self.bus_ids.min()}..{self.bus_ids.max()})")
        return int(idx[0])

    def branch_index(self, a: int, b: int, ckt: str | None = None) -> int:
        """The branch A-B (circuit ``ckt``; None: the only circuit between A and B). UsageError
        when there is none, or when A-B has parallel circuits and none is named."""
        f, t = self.branch["fbus"].astype(int), self.branch["tbus"].astype(int)
        idx = np.nonzero(((f == a) & (t == b)) | ((f == b) & (t == a)))[0]
        if len(idx) == 0:
            raise UsageError(f"no line {a}-{b} in the case {self.name}")
        cks = self.branch_ckts
        if ckt is None:
            if len(idx) > 1:
                raise UsageError(f"line {a}-{b} of case {self.name} has {len(idx)} parallel circuits "
                                 f"({', '.join(cks[i] for i in idx)}): name one as {a}-{b}:CKT")
            return int(idx[0])
        hit = [i for i in idx if cks[i] == str(ckt)]
        if not hit:
            raise UsageError(f"no circuit {ckt!r} on line {a}-{b} of case {self.name} "
                             f"(circuits {', '.join(cks[i] for i in idx)})")
        return int(hit[0])

    def line_index(self, item) -> int:
        """The branch of a trip item: (A, B) or (A, B, CKT)."""
        return self.branch_index(int(item[0]), int(item[1]), str(item[2]) if len(item) > 2 else None)
