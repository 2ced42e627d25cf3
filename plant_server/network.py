"""Network algebra for the dynamic model (eqs. 2-4 kept in full, not reduced away).

Loads are constant admittances at their power-flow voltage; each classical machine is a voltage
E'∠δ behind j x'_d connected to its terminal bus. For a network topology (pre-fault, fault-on,
post-fault) we precompute, once, the n_gen x n_gen complex matrix ``Zr`` with

    V_b = Zr @ (y_g * E + I_s)          (terminal-bus voltages from the injected currents)

where ``y_g = 1/(j x'_d)`` and ``I_s`` is the storage current at each terminal bus. The bus
admittance matrix is factorised with a sparse LU per topology and cached.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from plant_server.case import Case
from plant_server.powerflow import PowerFlowResult, build_ybus


@dataclass(frozen=True)
class Topology:
    """A network state: which lines are open, which buses are faulted (with what impedance),
    which machines are out of service (their EMF and x'_d leave; the bus stays, passive) and the
    loads switched in (constant admittance, S at 1.0 pu)."""
    open_lines: tuple[tuple, ...] = ()       # trip items (A, B) or (A, B, CKT)
    fault_bus: int | None = None
    fault_z: complex = 0j          # pu; 0 = solid (bolted) fault
    faults: tuple = ()             # further faults: ((bus, z), ...)
    gens_out: tuple = ()           # 0-based generator indices out of service
    loads: tuple = ()              # ((bus, S pu system base), ...)

    @classmethod
    def of(cls, st) -> "Topology":
        """The topology of a dess.config.events.GridState (one fault as fault_bus, as before)."""
        faults = sorted(st.faults.items())
        first = faults[0] if faults else (None, 0j)
        return cls(open_lines=tuple(st.open[i] for i in sorted(st.open)), fault_bus=first[0], fault_z=first[1],
                   faults=tuple(faults[1:]), gens_out=tuple(sorted(st.gens_out)),
                   loads=tuple(sorted(st.loads.items())))

    def all_faults(self):
        return (((self.fault_bus, self.fault_z),) if self.fault_bus is not None else ()) + tuple(self.faults)

    def key(self):
        lines = (tuple(sorted(map(int, l[:2]))) + tuple(str(c) for c in l[2:]) for l in self.open_lines)
        return (tuple(sorted(lines)), self.fault_bus, complex(self.fault_z), self.faults, self.gens_out,
                self.loads)


@dataclass
class Network:
    case: Case
    pf: PowerFlowResult
    y_load: np.ndarray = field(init=False)     # constant-admittance loads (pu), per bus
    gen_idx: np.ndarray = field(init=False)    # bus index of each generator's terminal
    _cache: dict = field(init=False, default_factory=dict)

    def __post_init__(self):
        c = self.case
        Sd = (c.bus["Pd_MW"] + 1j * c.bus["Qd_MVAr"]) / c.base_mva
        self.y_load = np.conj(Sd) / np.abs(self.pf.V) ** 2       # S = V conj(yV) -> y = conj(S)/|V|^2
        self.gen_idx = np.array([c.bus_index(b) for b in c.gen_buses])

    def y_network(self, topo: Topology) -> sp.csc_matrix:
        """Bus admittance with loads (no machines), lines of ``topo`` opened."""
        c = self.case
        on = c.branch["status"] > 0
        for item in topo.open_lines:
            on = on.copy()
            on[c.line_index(item)] = False
        y = self.y_load
        if topo.loads:                   # switched loads: y = conj(S) / |1.0|^2
            y = y.copy()
            for bus, S in topo.loads:
                y[c.bus_index(bus)] += np.conj(S)
        return (build_ybus(c, on) + sp.diags(y)).tocsc()

    def zr(self, topo: Topology, xdp: np.ndarray) -> np.ndarray:
        """Zr for ``topo`` with machines behind ``xdp`` (cached per topology)."""
        key = (topo.key(), tuple(np.round(xdp, 12)))
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        nb = self.case.n_bus
        Y = self.y_network(topo).tolil()
        for k, bi in enumerate(self.gen_idx):
            if k not in topo.gens_out:         # a tripped machine: no EMF, no x'_d
                Y[bi, bi] += 1.0 / (1j * xdp[k])
        keep = np.ones(nb, bool)
        for bus, z in topo.all_faults():
            fb = self.case.bus_index(bus)
            if z == 0:
                keep[fb] = False               # bolted fault: V = 0 at the faulted bus
            else:
                Y[fb, fb] += 1.0 / z
        Y = Y.tocsc()
        idx = np.nonzero(keep)[0]
        pos = -np.ones(nb, int)
        pos[idx] = np.arange(len(idx))
        lu = spla.splu(Y[idx][:, idx].tocsc())
        ng = len(self.gen_idx)
        Zr = np.zeros((ng, ng), complex)
        live = [k for k in range(ng) if keep[self.gen_idx[k]]]
        rhs = np.zeros((len(idx), len(live)), complex)
        for col, k in enumerate(live):
            rhs[pos[self.gen_idx[k]], col] = 1.0
        X = lu.solve(rhs)
        for col, k in enumerate(live):
            for r in live:
                Zr[r, k] = X[pos[self.gen_idx[r]], col]
        self._cache[key] = Zr
        return Zr

    def kron_terminal(self, topo: Topology = Topology()) -> np.ndarray:
        """Kron reduction of the network (loads as admittances, no machines) to the generator
        terminal buses: Y_red = Y_GG - Y_GL Y_LL^-1 Y_LG (the paper's Fig. 2)."""
        Y = self.y_network(topo).toarray()
        g = self.gen_idx
        l = np.setdiff1d(np.arange(self.case.n_bus), g)
        return Y[np.ix_(g, g)] - Y[np.ix_(g, l)] @ np.linalg.solve(Y[np.ix_(l, l)], Y[np.ix_(l, g)])
