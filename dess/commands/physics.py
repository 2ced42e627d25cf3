"""In-process physics commands: simulate, cct, eig, kron, paper."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import atomic_write_json, check_out_dir
from dess.config.numbers import jobs as jobs_type, positive_float, whole
from dess.config.scenario import add_scenario_arguments, scenario_from_args
from dess.studies.kron import kron_data
from plant_server.metrics import stabilisation_text


def _json_out(obj):
    from dess.config.files import to_json          # NaN / inf as null: a number that is none is no traceback
    sys.stdout.write(to_json(obj, indent=None, allow_nan=False) + "\n")


def _label(sc) -> str:
    """The controller as outputs name it: the spec, with --param values and a source hash for a plug-in."""
    from agents.plugins import label
    return label(sc)


def _check_out(args, default=None):
    out = getattr(args, "out", None) or default
    return None if out is None else check_out_dir(out)


def _prepare(args, controllers=None):
    """Scenario from args, checked against the case (bus, lines, topology) before any output.
    ``controllers``: the laws that will run (a list; True: the scenario's), whose gain flags
    (--k-cp, ...) are checked as --param is; None: not checked (commands that run several laws)."""
    from plant_server.case import case_for, check_event
    from topology.graph import load_graph
    from agents.plugins import check, check_gain_flags
    from dess.config.scenario import flags_given
    sc = scenario_from_args(args)
    check(sc)                     # the controller loads, takes its parameters (one line otherwise)
    if controllers is not None:
        check_gain_flags(sc, flags_given(args), None if controllers is True else controllers)
    load_graph(sc.topology)
    check_event(case_for(sc), sc)   # the scenario's case (read once per process)
    return sc


# ------------------------------------------------------------------------------ simulate
def cmd_simulate(args):
    out = _check_out(args)
    sc = _prepare(args, controllers=True)      # bad input refused before the heavy imports
    from dess.studies.plots import fig4
    from dess.studies.simulate import simulate
    from dess.studies.experiments import islanding_message, post_fault_islands
    from dess.studies.trajectories import write_trajectories
    parts = post_fault_islands(sc)
    if parts is not None:
        sys.stderr.write(f"dess simulate: warning: {islanding_message(sc, parts)}; the angle-spread "
                         "criterion compares machines that share no frequency\n")
    res = simulate(sc)
    s = res.summary()
    if hasattr(res, "link_stats"): s["links"] = res.link_stats
    if getattr(res, "controller_faults", None):
        s["controller_faults"] = res.controller_faults
        n = sum(f["count"] for f in res.controller_faults.values())
        first = next(iter(res.controller_faults.items()))
        sys.stderr.write(f"dess simulate: warning: the controller failed in {n} agent-steps (the agent held "
                         f"its last output); first, agent {first[0]} {first[1]['first']}\n")
    if parts is not None:
        s["islands"] = parts
    from dess.studies.attacks import attack_metrics, attack_text, has_attacks
    if has_attacks(sc):             # against the same run without the attacks
        s["attack"] = attack_metrics(sc, s)
    if out is not None:
        write_trajectories(res, out)
        atomic_write_json(out / "summary.json", {**s, "scenario": sc.to_dict()})
        fig4(res, out / "fig4.png")
        s["out"] = str(out)
    if args.json:
        _json_out(s)
    else:
        st = s["stabilization_time_s"]
        if "diverged_at_s" in s:
            print(f"{_label(sc)}: UNSTABLE: the integration diverged at t = {s['diverged_at_s']:g} s (a state not "
                  f"finite; the RK4 step dt_max_s = {sc.dt_max_s:g} s is too long for this system): no angle or "
                  f"frequency metric")
            return 0
        print(f"{_label(sc)}: {'stable' if s['stable'] else 'UNSTABLE'} (criterion: {s['criterion']}); "
              f"stabilisation time {stabilisation_text(st, sc)}; "
              f"max angle spread {s['max_angle_spread_deg']:.1f} deg; max |Δf| {s['max_freq_dev_hz']:.3f} Hz; "
              f"final COI Δf {s['final_freq_dev_hz']:+.3f} Hz; storage saturated {s['saturated_time_s']:.2f} agent-s")
        if "attack" in s:
            print(attack_text(s["attack"]))
    return 0


# ------------------------------------------------------------------------------ cct
def cmd_cct(args):
    sc = _prepare(args, controllers=True)
    from dess.studies.experiments import cct, islanding_message, stderr_progress
    prog = None if args.quiet else stderr_progress(f"CCT {_label(sc)}")
    r = cct(sc, tol=args.tol, t_max=args.t_max, progress=prog)
    if prog:
        prog.close()
    for w in r.warnings:
        sys.stderr.write(f"dess cct: warning: {w}\n")
    from plant_server.metrics import controller_fields
    d = {**r.to_dict(), "controller": sc.controller, **controller_fields(sc), "topology": sc.topology, "fault_bus": sc.fault_bus,
         "trip": sc.trip, "storage_model": sc.storage_model, "model": sc.model, "pss": sc.pss,
         **({"events": sc.events} if sc.events else {})}
    if r.status == "islanded":
        # not bad input (exit 0): the answer is that this trip has no CCT; say why on stderr
        from plant_server.case import case_for, island_generators
        d["island_generators"] = island_generators(case_for(sc), r.islands)
        sys.stderr.write(f"dess cct: {islanding_message(sc, r.islands)}; no CCT (no common frequency "
                         "between islands)\n")
    from dess.studies.attacks import has_attacks, without_attacks
    ref = None
    if has_attacks(sc):                 # the CCT under the attack against the same search without it
        ref = cct(without_attacks(sc), tol=args.tol, t_max=args.t_max)
        d["cct_without_attacks_s"] = ref.cct_s
    if args.json:
        _json_out(d)
    else:
        print(f"CCT {_label(sc)}: {r.describe()}  [{r.criterion}; tol {r.tol_s * 1e3:g} ms; {r.runs} runs]"
              + (f"; without the attacks: {ref.describe()}" if ref is not None else ""))
    return 0


# ------------------------------------------------------------------------------ eig
def cmd_eig(args):
    out = _check_out(args)
    sc = _prepare(args, controllers=True)
    from dess.studies.experiments import eig
    from dess.studies.plots import fig6
    d = eig(sc, form=args.form)
    from agents.plugins import effective_params
    integ = effective_params(sc).get("integrator")      # the law's own, --param or --integrator
    if out is not None:
        fig6(d["open"], d["closed"], out / "fig6.png", label=f"{_label(sc)}, {sc.topology} graph",
             sampled=d.get("sampled_eigs"), Ts_s=sc.Ts_s, detailed=sc.model == "detailed")
        atomic_write_json(out / "eig.json", d)
    if args.json:
        _json_out(d)
    else:
        print(f"open loop: max Re = {d['open_max_real']:.4g} 1/s; closed loop ({_label(sc)}, {sc.topology}): "
              f"max Re = {d['closed_max_real']:.4g} 1/s -> "
              f"{'asymptotically stable' if d['closed_asymptotically_stable'] else 'not asymptotically stable'}; "
              f"sampled every {sc.Ts_s:.4f} s"
              f"{f' ({integ} integral)' if integ else ''}: spectral radius "
              f"{d['sampled_spectral_radius']:.4f} -> {'unstable' if d['sampled_spectral_radius'] > 1 + 1e-9 else 'not growing'}")
    return 0


# ------------------------------------------------------------------------------ kron
def cmd_kron(args):
    import numpy as np
    from topology.graph import connect_components, derive_strongest
    from dess.studies.plots import fig2
    out = _check_out(args)
    from dess.config.scenario import Scenario
    from plant_server.case import case_for
    buses, B = kron_data(case_for(Scenario(case=args.case, dyr=args.dyr)))
    g = derive_strongest(B, k=2)
    gc, added = connect_components(g, B)
    d = {"buses": buses, "abs_B": B.tolist(), "graph_strongest_2": [list(e) for e in g.edges()],
         "components": g.components(), "connected_variant_adds": [list(e) for e in added]}
    if out is not None:
        fig2(B, buses, out / "fig2.png", graph=g)
        atomic_write_json(out / "kron.json", d)
    if args.json:
        _json_out(d)
    else:
        np.set_printoptions(precision=2, suppress=True, linewidth=160)
        print("|B| of the Kron-reduced network at terminal buses", buses)
        print(B)
        print("paper rule (2 strongest, two-way):", g.edges())
        print("components:", g.components(), "; connected variant adds", added)
    return 0


# ------------------------------------------------------------------------------ paper
def cmd_paper(args):
    from dess.studies.paper import run_paper
    out = _check_out(args)
    tol = args.tol
    sc = _prepare(args)
    if sc.fault_bus is None:
        raise UsageError("dess paper compares critical clearing times: it needs a fault (--fault-bus)")
    choices = None
    if not args.no_choices:           # the paper-choices section: its file checked before any work
        from dess.studies.paper_choices import STUDY_FILES, prepare
        study = prepare(sc, args.choices)
        if study is None:
            sys.stderr.write(f"dess paper: warning: the shipped study {STUDY_FILES[sc.model]} is not installed "
                             "(--choices FILE): the section of the paper's unstated choices is left out\n")
        else:
            from dess.studies.executors import make_executor
            choices = (make_executor(args.jobs, args.scheduler, args.scheduler_timeout), study)
    try:
        report = run_paper(sc, out, tol=tol, quiet=args.quiet, choices=choices)
    finally:
        if choices is not None:
            choices[0].close()
    if args.json:
        _json_out(report)
    else:
        print((out / "report.md").read_text())
    return 0


def scheduler_timeout_arg(p):
    """--scheduler-timeout of paper, study and screen."""
    p.add_argument("--scheduler-timeout", type=positive_float("scheduler-timeout"), default=3.0, metavar="S",
                   help="how long the scheduler and a first worker may take to answer, s (default 3)")


def register(sub):
    p = sub.add_parser("simulate", help="run one scenario in process")
    add_scenario_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--out", metavar="DIR", help="also write trajectories (CSV), summary and Fig. 4 here")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("cct", help="critical clearing time search")
    add_scenario_arguments(p)
    p.add_argument("--tol", type=positive_float("tol"), default=0.001, help="resolution, s (default 0.001)")
    p.add_argument("--t-max", type=positive_float("t-max"), default=1.0,
                   help="largest clearing time tried, s (default 1)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_cct)

    p = sub.add_parser("eig", help="eigenvalues of the linearised system, open and closed loop")
    add_scenario_arguments(p)
    p.add_argument("--form", choices=["exact", "paper"], default="exact",
                   help="exact Jacobian of our model, or eqs. 9-11 with constant |V| (default exact)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", metavar="DIR", help="write Fig. 6 and eig.json here")
    p.set_defaults(func=cmd_eig)

    p = sub.add_parser("kron", help="Kron-reduced susceptance at the terminal buses (Fig. 2), derived graph")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", metavar="DIR", help="write Fig. 2 and kron.json here")
    p.add_argument("--case", default="ieee39", metavar="NAME|FILE", help="grid case (default ieee39)")
    p.add_argument("--dyr", default=None, metavar="FILE", help="PSS/E dynamic data of a .raw case")
    p.set_defaults(func=cmd_kron)

    p = sub.add_parser("paper", help="the paper's whole comparison into logs/paper/")
    add_scenario_arguments(p)
    p.add_argument("--out", default="logs/paper", metavar="DIR")
    p.add_argument("--tol", type=positive_float("tol"), default=0.001, help="CCT resolution, s (default 0.001)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true")
    g = p.add_argument_group("the paper's unstated choices (a section of the report, cached in OUT/choices/)")
    g.add_argument("--no-choices", action="store_true", help="leave the section out (quick runs)")
    g.add_argument("--choices", metavar="FILE", help="the study to run (default: studies/paper_choices.toml, "
                   "or paper_choices_detailed.toml with --model detailed)")
    g.add_argument("--jobs", type=jobs_type(), default=1, help="local worker processes for it (default 1)")
    g.add_argument("--scheduler", metavar="ADDR", help="or a Dask scheduler, tcp://HOST:8786")
    scheduler_timeout_arg(g)
    p.set_defaults(func=cmd_paper)
