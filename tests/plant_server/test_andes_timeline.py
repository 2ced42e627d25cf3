"""The timeline's event kinds against ANDES 2.0 on IEEE 39 classical (references stored by
validation/andes_timeline.py: a generator trip, a load step, a fault with reclosing, two faults
in sequence, and the CCT of a fault with reclosing). Rotor angles relative to the centre of
inertia of the machines in service within 0.1 deg over 5 s; the CCT within 1 ms."""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from dess.config.events import parse_flag
from dess.config.scenario import Scenario
from dess.studies.simulate import simulate

DATA = Path(__file__).resolve().parents[1] / "data"


def _read(path: Path):
    text = path.read_text()
    flags = next(ln for ln in text.splitlines() if ln.startswith("# dess events: "))
    flags = flags.removeprefix("# dess events: ").split(" | ")
    body = [ln for ln in text.splitlines(keepends=True) if not ln.startswith("#")]
    return flags, body


def _scenario(flags) -> Scenario:
    return Scenario(fault_bus=None, trip=[], controller="none", tf_s=5.0,
                    events=[parse_flag(f) for f in flags]).validate()


def _coi_relative(delta, H, on):
    w = np.where(on, H[None, :], 0.0)
    coi = (delta * w).sum(axis=1) / w.sum(axis=1)
    return np.where(on, delta - coi[:, None], np.nan)


@pytest.mark.parametrize("name", ["gen_trip", "load_step", "reclose", "two_faults"])
def test_coi_relative_angles_match_andes_within_0_1_deg(name):
    flags, body = _read(DATA / f"andes_timeline_{name}.csv")
    data = np.loadtxt(io.StringIO("".join(body[1:])), delimiter=",")
    t, ref = data[:, 0], data[:, 1:]
    assert t[-1] >= 5.0 - 1e-9 and ref.shape[1] == 10
    r = simulate(_scenario(flags))
    ours = np.column_stack([np.interp(t, r.t, r.delta[:, i]) for i in range(10)])
    on = t[:, None] < r.gen_out_s[None, :] - 1e-12        # a tripped machine leaves the centre of inertia
    err = np.nanmax(np.abs(_coi_relative(ours, r.inertia_s, on) - _coi_relative(ref, r.inertia_s, on)))
    assert np.rad2deg(err) < 0.1, f"{name}: {np.rad2deg(err):.4f} deg"


def test_cct_with_reclosing_within_1_ms_of_andes():
    from dess.studies.experiments import is_stable
    flags, body = _read(DATA / "andes_timeline_cct.csv")
    lo, hi = (float(x) for x in body[1].strip().split(",")[1:])
    assert hi - lo <= 1e-3 + 1e-9
    sc = _scenario(flags)
    from dess.config.events import with_first_fault_duration
    assert is_stable(with_first_fault_duration(sc, lo - 1e-3))
    assert not is_stable(with_first_fault_duration(sc, hi + 1e-3))
