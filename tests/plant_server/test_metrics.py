"""Stabilisation time (plant_server.metrics): the instant after which every speed stays in the
band, counted only with the stated dwell before the horizon; no two horizons contradict."""
import math

import numpy as np
import pytest

from dess.config.scenario import Scenario
from dess.studies.simulate import simulate
from plant_server.metrics import stabilisation_text, stabilization_time

HZ = 2 * math.pi                       # rad/s per Hz


def _dev(t, hz):
    """One machine whose speed deviation is ``hz(t)`` Hz."""
    return np.asarray([[hz(x) * HZ] for x in t])


def test_definition_on_a_synthetic_record():
    t = np.arange(0, 10.0001, 0.01)
    # outside the band until 3.0 s (crossing at 3.0 exactly), inside after
    dev = _dev(t, lambda x: 0.2 if x < 3.0 else 0.0)
    assert stabilization_time(t, dev, 0.5, 0.05, dwell_s=2.0) == pytest.approx(2.5, abs=0.01)
    # the same record cut 1 s after the crossing: inside, but not for the dwell -> not settled
    cut = t <= 4.0 + 1e-9
    assert stabilization_time(t[cut], dev[cut], 0.5, 0.05, dwell_s=2.0) is None
    assert stabilization_time(t[cut], dev[cut], 0.5, 0.05, dwell_s=0.0) == pytest.approx(2.5, abs=0.01)
    # outside at the last sample: never
    dev2 = _dev(t, lambda x: 0.2 if x < 3.0 or x > 9.9 else 0.0)
    assert stabilization_time(t, dev2, 0.5, 0.05, dwell_s=0.0) is None
    # never left the band after the fault: 0
    assert stabilization_time(t, _dev(t, lambda x: 0.0), 0.5, 0.05, dwell_s=2.0) == 0.0


def _consistent(answers):
    """Pairs of horizons whose answers contradict: two different times, a time T at one horizon and
    "not settled" at a longer one, or "not settled by tf_a" where a longer horizon says that T +
    dwell <= tf_a (tf_a's data would have shown it)."""
    bad = []
    for ta, a, dwell in answers:
        for tb, b, _ in answers:
            if a is not None and b is not None and abs(a - b) > 1e-9:
                bad.append((ta, a, tb, b))
            elif a is not None and b is None and tb > ta:
                bad.append((ta, a, tb, b))
            elif a is None and b is not None and 0.5 + b + dwell <= ta + 1e-9:
                bad.append((ta, a, tb, b))
    return bad


@pytest.mark.parametrize("kw", [{}, {"integrator": "backward"}])
def test_paper_coop_run_gives_no_contradicting_horizons(kw):
    """The paper's coop run at tf 10, 12, 15, 20 s. With the forward-Euler integral (the default)
    the speeds leave the band again and again (the sampled loop's limit cycle); the old rule (in
    the band at the last sample) gave a time at tf 15 (14.43 s) and none at 10, 12, 20. Now every
    horizon says not settled. With the backward-Euler integral every horizon gives one time."""
    answers = []
    for tf in (10.0, 12.0, 15.0, 20.0):
        sc = Scenario(tf_s=tf, **kw)
        s = simulate(sc).summary()
        assert s["stable"]
        answers.append((tf, s["stabilization_time_s"], sc.settle_dwell_s))
    assert _consistent(answers) == []
    times = {a for _, a, _ in answers}
    if kw:
        assert len(times) == 1 and 4.0 < next(iter(times)) < 4.5       # 4.26 s measured
    else:
        assert times == {None}
        assert stabilisation_text(None, Scenario(tf_s=15.0)) == "not settled by tf = 15 s (±0.05 Hz, 2-s dwell)"


def test_wording_from_a_summary_or_a_scenario():
    sc = Scenario(tf_s=12.0, settle_dwell_s=1.5)
    s = simulate(sc.replace(tf_s=1.0, fault_bus=None, trip=[])).summary()
    assert stabilisation_text(None, s) == "not settled by tf = 1 s (±0.05 Hz, 1.5-s dwell)"
    assert stabilisation_text(None, sc) == "not settled by tf = 12 s (±0.05 Hz, 1.5-s dwell)"
    assert stabilisation_text(4.2551, sc) == "4.26 s"
    assert "held for at least 1.5 s before tf = 1 s" in s["stabilisation"]


def test_the_run_summary_line_has_the_same_wording():
    """dess run's one-line summary said "never within the band": the same words as every command now."""
    from plant_server.report import one_line
    s = {**simulate(Scenario(tf_s=3.0)).summary(), "run": "r", "steps": 90, "n_steps": 90, "wall_s": 1.0,
         "steps_per_s": 90, "deadline_misses": 0, "rejected_messages": 0}
    assert ", stabilisation not settled by tf = 3 s (±0.05 Hz, 2-s dwell), " in one_line(s)
    assert stabilisation_text(None, {"stabilization_time_s": None}) == "not settled by tf"
