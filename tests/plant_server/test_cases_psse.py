"""PSS/E raw and dyr readers on the cases ANDES ships (read from the installed ANDES: GPL-3, not
copied here) and on small hand-written files."""
from pathlib import Path

import numpy as np
import pytest

import andes
from dess.config.errors import UsageError
from dess.config.scenario import Scenario
from plant_server.case import case_for, check_event, islands
from plant_server.cases.psse_dyr import parse_dyr, read_dyr
from plant_server.cases.psse_raw import read_raw
from plant_server.cases.registry import load_case_file
from plant_server.powerflow import solve_power_flow

CASES = Path(andes.__file__).parent / "cases"
KUNDUR, KUNDUR_GENCLS, KUNDUR_FULL = (CASES / "kundur" / f for f in ("kundur.raw", "kundur_gencls.dyr",
                                                                     "kundur_full.dyr"))
WECC, WECC_GENCLS = CASES / "wecc" / "wecc.raw", CASES / "wecc" / "wecc_gencls.dyr"
NPCC, NPCC_FULL = CASES / "npcc" / "npcc.raw", CASES / "npcc" / "npcc_full.dyr"
IEEE39_RAW = CASES / "ieee39" / "ieee39.raw"
IEEE14_RAW, WSCC9_RAW = CASES / "ieee14" / "ieee14.raw", CASES / "wscc9" / "wscc9.raw"
PFLOW = Path(__file__).resolve().parents[1] / "data" / "andes_cases_pflow.csv"


def test_raw_versions_and_sizes():
    k = read_raw(KUNDUR)          # v32
    assert (k.n_bus, k.n_gen, len(k.branch["fbus"])) == (10, 4, 15)
    w = read_raw(WECC)
    assert (w.n_bus, w.n_gen) == (179, 29)
    n = read_raw(NPCC)
    assert (n.n_bus, n.n_gen) == (140, 48)
    e = read_raw(IEEE39_RAW)      # v33
    assert e.n_bus == 39


def test_machines_and_circuits_identified_as_psse_does():
    n = read_raw(NPCC)
    # two machines at bus 23 and at bus 54: separate generators with their own ids
    at23 = [g for g in n.gen_ids if g[0] == 23]
    assert len(at23) == 2 and len(set(at23)) == 2
    k = read_raw(KUNDUR)
    # 7-8 has three parallel circuits '1', '2', '3'
    assert sorted(c for f, t, c in zip(k.branch["fbus"], k.branch["tbus"], k.branch_ckts)
                  if {int(f), int(t)} == {7, 8}) == ["1", "2", "3"]
    with pytest.raises(UsageError, match=r"line 7-8 .* 3 parallel circuits \(1, 2, 3\)"):
        k.branch_index(7, 8)
    assert k.branch_index(8, 7, "2") != k.branch_index(7, 8, "1")
    with pytest.raises(UsageError, match="no circuit '9'"):
        k.branch_index(7, 8, "9")


def test_islanding_is_circuit_aware():
    k = read_raw(KUNDUR)
    assert len(islands(k, [(7, 8, "1")])) == 1
    assert len(islands(k, [(7, 8, "1"), (7, 8, "2"), (7, 8, "3")])) == 2


def test_power_flow_matches_the_file_solution():
    """The raw files carry their solved voltages (rawd32 of a solved case): our NR from the
    file's data lands on them (within 2e-5 pu and 3e-3 deg: the files give 5 and 4 decimals)."""
    for raw, dvm, dva in ((KUNDUR, 2e-5, 3e-3), (WECC, 2e-5, 2e-3), (NPCC, 2e-5, 2e-3)):
        c = read_raw(raw)
        pf = solve_power_flow(c)
        assert pf.mismatch < 1e-9
        assert np.max(np.abs(pf.Vm - c.bus["Vm_pu"])) < dvm, raw.name
        ref = c.bus_index(int(c.bus_ids[c.bus["type"] == 3][0]))
        va = pf.Va_deg - pf.Va_deg[ref] - (c.bus["Va_deg"] - c.bus["Va_deg"][ref])
        assert np.max(np.abs(va)) < dva, raw.name


def test_switched_shunts_hold_binit_and_stat_in_v32_and_v33(tmp_path):
    """v32 and v33 switched shunts: I, MODSW, ADJM, STAT, VSWHI, VSWLO, SWREM, RMPCT, RMIDNT, BINIT, ...
    ieee14.raw (v32) has 19 and 15 Mvar at buses 9 and 14 (not RMPCT's 100), ieee39.raw (v33) 100 and 200
    at buses 4 and 5; STAT 0 takes a shunt out in either version."""
    c = read_raw(IEEE14_RAW)
    assert c.bus["Bs_MVAr"][c.bus_index(9)] == 19.0 and c.bus["Bs_MVAr"][c.bus_index(14)] == 15.0
    e = read_raw(IEEE39_RAW)
    assert e.bus["Bs_MVAr"][e.bus_index(4)] == 100.0 and e.bus["Bs_MVAr"][e.bus_index(5)] == 200.0
    for src, bus in ((IEEE14_RAW, 9), (IEEE39_RAW, 4)):
        lines = src.read_text().splitlines()
        k = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith(f"{bus},1,0,1,"))
        lines[k] = lines[k].replace(f"{bus},1,0,1,", f"{bus},1,0,0,", 1)
        p = tmp_path / src.name
        p.write_text("\n".join(lines) + "\n")
        assert read_raw(p).bus["Bs_MVAr"][c.bus_index(bus) if src is IEEE14_RAW else e.bus_index(bus)] == 0.0


@pytest.mark.parametrize("name", ["ieee14/ieee14.raw", "wscc9/wscc9.raw"])
def test_raw_as_shipped_matches_andes_power_flow(name):
    """The raw files as ANDES ships them, read here and solved by our NR, against ANDES's own power flow
    of the same file (tests/data/andes_cases_pflow.csv, validation/andes_cases.py --pflow): within 1e-6 pu
    and 1e-6 deg. Before the v32 switched-shunt fix ieee14 was 0.32 pu and 6.6 deg off (bus 14). (kundur,
    wecc, npcc and ieee39 agree to 2e-6 pu but only 1e-5..5e-4 deg: test_cases_matpower holds them at 1e-3.)"""
    import io

    import pandas as pd
    lines = [ln for ln in PFLOW.read_text().splitlines(keepends=True) if not ln.startswith("#")]
    df = pd.read_csv(io.StringIO("".join(lines)))
    ref = df[df["case"] == name]
    assert len(ref)
    c = read_raw(CASES / name)
    pf = solve_power_flow(c)
    idx = [c.bus_index(int(b)) for b in ref["bus"]]
    assert np.max(np.abs(pf.Vm[idx] - ref["Vm_pu"].to_numpy())) < 1e-6
    assert np.max(np.abs(pf.Va_deg[idx] - ref["Va_deg"].to_numpy())) < 1e-6


def test_machines_on_one_bus_share_its_q_as_the_file_does():
    """NPCC bus 23 has two 300-MVA machines at 276.65 and 226.35 MW with 10.788 and 8.827 Mvar in the solved raw:
    the bus's Q is split as the file splits it (what ANDES keeps), not by MVA base (which would give equal halves)."""
    c = read_raw(NPCC)
    pf = solve_power_flow(c)
    k1, k2 = c.gen_ids.index((23, "1")), c.gen_ids.index((23, "2"))
    q = pf.S_gen.imag * c.base_mva
    assert q[k1] == pytest.approx(10.788, abs=2e-3) and q[k2] == pytest.approx(8.827, abs=2e-3)
    assert pf.S_gen.real[k1] * c.base_mva == pytest.approx(276.65)

def test_dyr_records_structure():
    d = read_dyr(NPCC_FULL)
    assert len(d.dyn) == 48
    models = sorted({r["machine"]["model"] for r in d.dyn.values()})
    assert models == ["GENCLS", "GENROU"]
    n_ex = sum("exciter" in r for r in d.dyn.values())
    assert n_ex == 24 and all(r["exciter"]["model"] == "IEEEX1" for r in d.dyn.values() if "exciter" in r)
    g = d.dyn[(21, "1")]
    assert g["machine"]["model"] == "GENROU" and g["machine"]["H"] == 4.64 and g["machine"]["Xd1"] == 0.36
    assert g["governor"]["model"] == "TGOV1" and g["governor"]["R"] == 0.03
    k = read_dyr(KUNDUR_FULL)
    assert k.unsupported == {"EXDC2": 4} and k.ignored == {"TOGGLE": 1}


def test_dyr_record_spans_lines_comment_after_slash():
    text = ("1 'GENCLS' 1 3.0\n 0.5 / machine 1\n 2 'GENCLS' 'G2' 4.0 0.0 /\n"
            "2 'TGOV1' G2 0.05 0.5 1.0 0.0 2.1 7.0 0.0 / comment\n 3 'EXDC2 ' 1 1 2 3 /\n")
    d = parse_dyr(text, "x.dyr")
    assert d.dyn[(1, "1")]["machine"] == {"model": "GENCLS", "line": 1, "H": 3.0, "D": 0.5}
    assert d.dyn[(2, "G2")]["governor"]["T3"] == 7.0
    assert d.dyn[(2, "G2")]["governor"]["line"] == 4          # the record's first line, for messages
    assert d.unsupported == {"EXDC2": 1}
    with pytest.raises(UsageError, match=r"x.dyr:1: GENCLS has 2 parameters"):
        parse_dyr("1 'GENCLS' 1 3.0 /\n", "x.dyr")
    with pytest.raises(UsageError, match=r"x.dyr:2: record without its closing '/'"):
        parse_dyr("1 'GENCLS' 1 3.0 0 /\n2 'GENCLS' 1 3.0 0\n", "x.dyr")


def test_classical_machines_from_genrou_on_system_base():
    c = load_case_file(str(NPCC), str(NPCC_FULL))
    d = read_dyr(NPCC_FULL)
    k = c.gen_ids.index((21, "1"))
    mb = c.gen["mBase_MVA"][k]
    assert c.mach["xdp_pu"][k] == pytest.approx(0.36 * 100 / mb)
    assert c.mach["H_s"][k] == pytest.approx(4.64 * mb / 100)
    assert any("GENROU" in n and "system base" in n for n in c.notes)
    assert c.dyn == d.dyn


def test_unsupported_record_warns_once_or_is_refused_when_strict(capsys):
    sc = Scenario(case=str(KUNDUR), dyr=str(KUNDUR_FULL), trip=[[7, 8, "1"]], fault_bus=7)
    check_event(case_for(sc), sc)             # the notes come once the scenario fits the case
    err = capsys.readouterr().err
    assert err.count("EXDC2 (4)") == 1
    check_event(case_for(sc), sc)             # cached: said once per process
    assert "EXDC2" not in capsys.readouterr().err
    with pytest.raises(UsageError, match=r"kundur_full.dyr: records dess does not model \(--strict\): EXDC2 \(4\)"):
        case_for(sc.replace(strict=True))


def test_trip_with_circuit_in_scenario_round_trip():
    sc = Scenario(trip=[[7, 8, "2"], [16, 17]]).validate()
    assert sc.to_dict()["trip"] == [[7, 8, "2"], [16, 17]]
    assert Scenario().to_dict()["trip"] == [[16, 17]]
    assert Scenario.from_dict(sc.to_dict()).trip == sc.trip


@pytest.mark.parametrize("raw,dyr", [(KUNDUR, KUNDUR_GENCLS), (WECC, WECC_GENCLS), (NPCC, NPCC_FULL)])
def test_no_fault_run_stays_at_the_power_flow_equilibrium(raw, dyr):
    """Machines initialised from our power flow with loads as impedances: no event, no motion."""
    from dess.studies.simulate import simulate
    sc = Scenario(case=str(raw), dyr=str(dyr), fault_bus=None, trip=[], tf_s=1.0, controller="none",
                  topology="none")
    r = simulate(sc)
    assert r.delta.shape[1] == case_for(sc).n_gen
    assert np.max(np.abs(r.delta - r.delta[0])) < 1e-8
    assert np.max(np.abs(r.d_omega)) < 1e-8


def test_npcc_classical_fault_run_48_machines():
    """NPCC (48 machines, two pairs sharing a bus): GENROU records give x'd and H; a fault at bus
    30 cleared by opening 30-31 after 0.1 s stays stable over 10 s."""
    from dess.studies.simulate import simulate
    sc = Scenario(case=str(NPCC), dyr=str(NPCC_FULL), fault_bus=30, trip=[[30, 31]], controller="none",
                  topology="none")
    r = simulate(sc)
    s = r.summary()
    assert r.delta.shape[1] == 48 and s["stable"] and s["case"] == "npcc"
    assert 10 < s["max_angle_spread_deg"] < 180


def test_three_winding_transformer_and_unsupported_version_are_refused(tmp_path):
    lines = KUNDUR.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("1,     5,     0,'1 '"))
    lines[k] = lines[k].replace("1,     5,     0,", "1,     5,     6,", 1)
    p = tmp_path / "k3.raw"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(UsageError, match=rf"k3.raw:{k + 1}: three-winding transformer 1-5-6 is not supported"):
        read_raw(p)
    lines = KUNDUR.read_text().splitlines()
    lines[0] = lines[0].replace("  32,", "  34,", 1)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(UsageError, match=r"k3.raw:1: PSS/E raw version 34 is not supported \(versions 32, 33\)"):
        read_raw(p)


def test_islanding_after_a_trip_of_every_circuit_is_reported():
    from dess.studies.experiments import islanding_message, post_fault_islands
    sc = Scenario(case=str(KUNDUR), dyr=str(KUNDUR_GENCLS), fault_bus=7,
                  trip=[[7, 8, "1"], [7, 8, "2"], [7, 8, "3"]], controller="none", topology="none")
    parts = post_fault_islands(sc)
    assert parts is not None and len(parts) == 2
    assert "the trip of 7-8:1, 7-8:2, 7-8:3 islands the network" in islanding_message(sc, parts)
    assert post_fault_islands(sc.replace(trip=[[7, 8, "1"]])) is None
