"""ANDES references for the event kinds of a scenario's timeline (issue 22), IEEE 39-bus classical.

The system is validation/andes_ieee39.py's (dess's CSVs, GENCLS with M = 2H, x'd, D = 0, constant-impedance
loads in the TDS, implicit trapezoid at h = 1/1200 s for trajectories and 1/600 s for the CCT, Newton tol 1e-8),
with these events in ANDES's own models:

  * ``gen_trip``   generator 4 (bus 33) tripped at 1.0 s: ``Toggle`` of its GENCLS (ANDES zeroes its
                   equations: no current, the rotor frozen; its bus stays as a passive node);
  * ``load_step``  300 MW + 100 Mvar switched in at bus 16 at 1.0 s: a ``Shunt`` g = 3.0, b = -1.0 pu (100 MVA),
                   off at the power flow and toggled on (dess's ``load`` event: constant impedance, S at 1.0 pu);
  * ``reclose``    fault at bus 16 at 0.5 s, cleared at 0.6 s with line 16-17 opened, line reclosed at 1.1 s;
  * ``two_faults`` fault at bus 16 at 0.5 s, cleared at 0.6 s opening 16-17; fault at bus 4 at 1.5 s, cleared
                   at 1.6 s opening 4-14;
  * ``cct_reclose`` (bracket only): fault at bus 17 at 0.5 s cleared after c opening 16-17, reclosed 0.5 s after
                   the clearing; bisected to 1 ms at h = 1/600 s.

ANDES's Newton guesses after an event (the false roots of validation/andes_npcc.py):
  * after a clearing, ANDES restores the pre-fault algebraic variables but keeps the fault-end bus angles;
    the script restores the pre-fault angles too (andes_npcc._restore_angles_too), and refuses a run whose
    cleared bus is below 0.3 pu 10 ms after its clearing;
  * at a reclose, unmodified ANDES aborts ("Time step reduced to zero", at 1.1 s in ``reclose``: 39 deg across
    16-17 when it closes; closes at 0.62 s and 0.8 s, 11 and 24 deg, converge). The script gives Newton the
    network's own solution as its guess: the bus voltages of the reclosed network (constant-impedance loads,
    each GENCLS's E' behind x'd, E' from ANDES's terminal voltage and current just before) by one linear solve.
    It changes the starting point only; the run is refused unless ANDES's converged bus voltages one step later
    are within 0.05 pu of that guess (the physical root, not another one).

Stored: tests/data/andes_timeline_<name>.csv: delta (rad, absolute, the slack's angle 0 at t = 0) of the
generators at buses 30..39 on a 0.01-s grid over 0..5 s; the header holds the same events as dess ``--event``
entries (the test reads them from there) and, for cct_reclose, the bracket (tests/data/andes_timeline_cct.csv).

Usage:  python validation/andes_timeline.py [gen_trip load_step reclose two_faults cct_reclose]   (all by default)
"""
from __future__ import annotations

import argparse
import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np

import andes

sys.path.insert(0, str(Path(__file__).resolve().parent))
import andes_ieee39 as A  # noqa: E402
import andes_npcc  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "tests" / "data"
TF = 5.0
H_CCT = 1.0 / 600.0


def _line(ss, a, b):
    return A._line_idx(ss, a, b)


def _fault(ss, name, bus, tf, tc, trip):
    ss.add("Fault", dict(idx=name, bus=bus, tf=tf, tc=tc, xf=A.FAULT_XF, rf=0.0))
    ss.add("Toggle", dict(idx=f"T{name}", model="Line", dev=_line(ss, *trip), t=tc))


def _gen_trip(ss):
    ss.add("Toggle", dict(idx="TG", model="GENCLS", dev="GENCLS_33", t=1.0))


def _load_step(ss):
    ss.add("Shunt", dict(idx="SH_LOAD", bus=16, Sn=100.0, Vn=345.0, g=3.0, b=-1.0, u=0))
    ss.add("Toggle", dict(idx="TL", model="Shunt", dev="SH_LOAD", t=1.0))


def _reclose(ss, t_fault=0.5, clear=0.1, bus=16, after=0.5):
    _fault(ss, "F1", bus, t_fault, t_fault + clear, (16, 17))
    ss.add("Toggle", dict(idx="TR", model="Line", dev=_line(ss, 16, 17), t=t_fault + clear + after))


def _two_faults(ss):
    _fault(ss, "F1", 16, 0.5, 0.6, (16, 17))
    _fault(ss, "F2", 4, 1.5, 1.6, (4, 14))


# name -> (the ANDES events, the same as dess --event entries, the clearings to guard: (bus, t_clear))
CASES = {
    "gen_trip": (_gen_trip, ["gen_trip t_s=1.0 gen=4"], []),
    "load_step": (_load_step, ["load t_s=1.0 bus=16 p_mw=300 q_mvar=100"], []),
    "reclose": (_reclose, ["fault t_s=0.5 bus=16", "clear t_s=0.6 bus=16", "open t_s=0.6 branch=16-17",
                           "close after_clear_s=0.5 branch=16-17"], [(16, 0.6)]),
    "two_faults": (_two_faults, ["fault t_s=0.5 bus=16", "clear t_s=0.6 bus=16", "open t_s=0.6 branch=16-17",
                                 "fault t_s=1.5 bus=4", "clear t_s=1.6 bus=4", "open t_s=1.6 branch=4-14"],
                   [(16, 0.6), (4, 1.6)]),
}
CCT_EVENTS = ["fault t_s=0.5 bus=17", "clear t_s=0.6 bus=17", "open t_s=0.6 branch=16-17",
              "close after_clear_s=0.5 branch=16-17"]


# ------------------------------------------------------------------------- the reclose guess
_GUESSES: list = []          # (t, V guess in ANDES bus order) of every reclose of the current run


def _network_guess(ss) -> np.ndarray:
    """Bus voltages of ANDES's network as it is now (lines in service per Line.u), loads as constant
    impedance at dess's power-flow voltage, each GENCLS as E' behind x'd with E' from its terminal voltage and
    current of the last solution: one linear solve (dess's network algebra, plant_server.network)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from plant_server.case import load_case
    from plant_server.network import Network
    from plant_server.powerflow import build_ybus, solve_power_flow
    case = load_case()
    net = Network(case, solve_power_flow(case))
    on = case.branch["status"] > 0
    for k in range(ss.Line.n):
        if ss.Line.u.v[k] == 0:
            on[case.line_index((int(ss.Line.bus1.v[k]), int(ss.Line.bus2.v[k])))] = False
    Y = (build_ybus(case, on) + sp.diags(net.y_load)).tolil()
    y = ss.dae.y
    bus_ids = [int(b) for b in ss.Bus.idx.v]
    V_now = y[ss.Bus.v.a] * np.exp(1j * y[ss.Bus.a.a])
    I = np.zeros(case.n_bus, complex)
    g = ss.GENCLS
    for k in range(g.n):
        if g.u.v[k] == 0:
            continue
        b = int(g.bus.v[k])
        V = V_now[bus_ids.index(b)]
        S = y[g.Pe.a[k]] + 1j * y[g.Qe.a[k]]
        xd1 = float(g.xd1.v[k])
        E = V + 1j * xd1 * np.conj(S / V)
        bi = case.bus_index(b)
        Y[bi, bi] += 1.0 / (1j * xd1)
        I[bi] += E / (1j * xd1)
    Vb = spla.spsolve(Y.tocsc(), I)
    return np.array([Vb[case.bus_index(b)] for b in bus_ids])


def _install_reclose_guess() -> None:
    """At a Toggle that closes a Line, Newton starts from the reclosed network's linear solution."""
    from andes.models.timer import Toggle
    if getattr(Toggle, "_dess_guess", False):
        return
    switch0 = Toggle._u_switch

    def _u_switch(self, is_time):
        ss = self.system
        closing = any(is_time[i] and self.u.v[i] and self.model.v[i] == "Line"
                      and ss.Line.get(src="u", attr="v", idx=self.dev.v[i]) == 0 for i in range(self.n))
        action = switch0(self, is_time)
        if closing:
            V = _network_guess(ss)
            ss.dae.y[ss.Bus.v.a] = np.abs(V)
            ss.dae.y[ss.Bus.a.a] = np.angle(V)
            _GUESSES.append((float(ss.dae.t), V))
        return action

    Toggle._u_switch, Toggle._dess_guess = _u_switch, True


# ------------------------------------------------------------------------- runs
def build(events, h: float):
    """andes_ieee39's system without its own fault, with ``events(ss)`` added before the setup."""
    andes_npcc._restore_angles_too()
    _install_reclose_guess()
    setup0 = andes.System.setup

    def setup(self):
        events(self)
        return setup0(self)

    andes.System.setup = setup
    try:
        return A.build_system(t_fault=None, h=h)
    finally:
        andes.System.setup = setup0


def _guard(ss, t, y, clearings) -> dict:
    """The false-root guards (module docstring); returns the measured values."""
    ids = list(ss.Bus.idx.v)
    out = {}
    for bus, tc in clearings:
        if t[-1] < tc + 0.01:
            continue
        v = y[int(np.searchsorted(t, tc + 0.01)), ss.Bus.v.a[ids.index(bus)]]
        out[f"V{bus}_10ms_after_clear_pu"] = float(v)
        if not v > 0.3:
            raise RuntimeError(f"ANDES: bus {bus} at {v:.3f} pu 10 ms after its clearing: a false root")
    for tg, V in _GUESSES:
        i = int(np.searchsorted(t, tg + 1e-9))
        if i >= len(t):
            raise RuntimeError(f"ANDES stopped at the reclose at {tg:g} s")
        Va = y[i, ss.Bus.v.a] * np.exp(1j * y[i, ss.Bus.a.a])
        d = float(np.max(np.abs(Va - V)))
        out[f"reclose_{tg:g}s_guess_to_root_pu"] = d
        if not d < 0.05:
            raise RuntimeError(f"ANDES: the reclose at {tg:g} s converged {d:.3f} pu from the network's "
                               f"solution: not the physical root")
    return out


def run(events, clearings=(), h: float = A.H_STEP, tf: float = TF) -> dict:
    _GUESSES.clear()
    ss = build(events, h)
    A.power_flow(ss)
    ss.TDS.config.tf = tf
    t0 = time.perf_counter()
    ss.TDS.run()
    wall = time.perf_counter() - t0
    t = np.asarray(ss.dae.ts.t, float)
    x = np.asarray(ss.dae.ts.x, float)
    y = np.asarray(ss.dae.ts.y, float)
    guards = _guard(ss, t, y, clearings)
    d = x[:, A._gen_addr(ss, "delta")]
    on = np.asarray(ss.GENCLS.u.v) > 0          # at the end: a tripped machine's frozen angle leaves the spread
    order = [list(int(b) for b in ss.GENCLS.bus.v).index(b) for b in A.GEN_BUSES]
    on = on[order]
    spread = np.degrees(d[:, on].max(axis=1) - d[:, on].min(axis=1))
    reached = float(t[-1])
    grid = np.round(np.arange(int(round(tf / A.GRID_DT)) + 1) * A.GRID_DT, 10)
    return {"t": grid, "delta": A._to_grid(t, d, grid) if reached >= tf - 1e-9 else None, "wall_s": wall,
            "reached_s": reached, "max_spread_deg": float(np.nanmax(spread)), "guards": guards,
            "stable": reached >= tf - 1e-9 and bool(np.all(np.isfinite(spread))) and spread.max() < 180}


def write(name: str, res: dict, flags, cmd: str) -> Path:
    path = OUT / f"andes_timeline_{name}.csv"
    cols = ["t_s"] + [f"delta_{b}_rad" for b in A.GEN_BUSES]
    rows = np.column_stack([res["t"], res["delta"]])
    hdr = [f"# ANDES {andes.__version__} reference, IEEE 39-bus classical (validation/andes_timeline.py, "
           f"case {name}): GENCLS M=2H, x'd Athay/Pai, D=0; loads constant impedance; trapezoid h=1/1200 s.",
           "# dess events: " + " | ".join(flags),
           "# guards (false roots, see the script): " + ", ".join(f"{k} {v:.4g}" for k, v in res["guards"].items()),
           "# delta: absolute rotor angle (rad), slack bus 31 at angle 0 at t=0; 0.01-s grid.",
           f"# Generated {_dt.date.today().isoformat()} by: {cmd}"]
    with open(path, "w") as fh:
        fh.write("\n".join(hdr) + "\n" + ",".join(cols) + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt="%.10g")
    return path


def stable(c: float) -> bool:
    r = run(lambda ss: _reclose(ss, 0.5, c, 17, 0.5), [(17, 0.5 + c)], h=H_CCT)
    print(f"  cct_reclose clear {c:.4f} s: {'stable' if r['stable'] else 'unstable'} "
          f"(max spread {r['max_spread_deg']:.0f} deg)", flush=True)
    return r["stable"]


def cct_bracket(lo: float, hi: float, tol: float = 1e-3) -> tuple[float, float]:
    if not stable(lo) or stable(hi):
        raise RuntimeError(f"[{lo}, {hi}] is no bracket")
    while hi - lo > tol + 1e-12:
        mid = round((lo + hi) / 2, 6)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=[*CASES, "cct_reclose"])
    ap.add_argument("--guess", type=float, nargs=2, default=(0.20, 0.24), metavar=("LO", "HI"),
                    help="the CCT bracket to start from (s)")
    a = ap.parse_args(argv)
    cmd = "python validation/andes_timeline.py " + " ".join(sys.argv[1:] if argv is None else argv)
    for name in a.cases:
        if name == "cct_reclose":
            lo, hi = cct_bracket(*a.guess)
            path = OUT / "andes_timeline_cct.csv"
            path.write_text(f"# ANDES {andes.__version__}: CCT of the fault at bus 17 (0.5 s) cleared opening 16-17 "
                            f"and reclosed 0.5 s after the clearing, IEEE 39 classical, h=1/600 s, 5 s, 180 deg.\n"
                            f"# dess events: {' | '.join(CCT_EVENTS)}\n# Generated {_dt.date.today().isoformat()} "
                            f"by: {cmd}\ncase,stable_s,unstable_s\ncct_reclose,{lo:.4f},{hi:.4f}\n")
            print(f"cct_reclose: [{lo:.4f}, {hi:.4f}] s -> {path}")
            continue
        events, flags, clearings = CASES[name]
        r = run(events, clearings)
        if r["delta"] is None:
            raise RuntimeError(f"{name}: ANDES stopped at {r['reached_s']:.4f} s")
        print(f"{name}: wall {r['wall_s']:.1f} s, max spread {r['max_spread_deg']:.1f} deg, guards {r['guards']} "
              f"-> {write(name, r, flags, cmd)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
