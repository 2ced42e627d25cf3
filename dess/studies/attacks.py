"""What an attack cost: a run with the scenario's attack events against the same run without
them (issue 25's resilience metrics). ``dess simulate`` adds it to its summary (``attack``)
when the timeline has attacks; the attack study (studies/attacks.toml) reads the CCT under
attack with ``dess cct`` (the attack windows are absolute times: a CCT search moves the
clearing, not the attack).
"""
from __future__ import annotations

from dess.config.attack_events import ATTACK_KINDS


def without_attacks(sc):
    """``sc`` with its attack events left out (the reference run)."""
    return sc.replace(events=[e for e in sc.events if e.get("kind") not in ATTACK_KINDS])


def has_attacks(sc) -> bool:
    return any(e.get("kind") in ATTACK_KINDS for e in (sc.events or ()))


def attack_metrics(sc, summary: dict) -> dict:
    """The attacked run's ``summary`` against the run without the attacks: the largest angle
    spread and frequency deviation of both, the storage energy the attack cost (MJ, |P_s|
    integrated: positive = the storage worked harder), stability of both, the windows."""
    from dess.config.events import attack_spans
    from dess.studies.simulate import simulate
    ref = simulate(without_attacks(sc)).summary()
    keys = ("max_angle_spread_deg", "max_freq_dev_hz", "storage_energy_MJ")
    return {
        "attacks": [{"from_s": a, "until_s": b, "attack": txt} for a, b, txt in attack_spans(sc)],
        "stable": summary["stable"], "stable_without": ref["stable"],
        **{k: summary[k] for k in keys},
        **{f"{k}_without": ref[k] for k in keys},
        "storage_energy_cost_MJ": summary["storage_energy_MJ"] - ref["storage_energy_MJ"],
        "max_angle_spread_increase_deg": summary["max_angle_spread_deg"] - ref["max_angle_spread_deg"],
        "max_freq_dev_increase_hz": summary["max_freq_dev_hz"] - ref["max_freq_dev_hz"],
    }


def attack_text(m: dict) -> str:
    """One line of :func:`attack_metrics`."""
    return (f"attack ({len(m['attacks'])} window{'s' if len(m['attacks']) != 1 else ''}): max angle spread "
            f"{m['max_angle_spread_deg']:.1f} deg (without {m['max_angle_spread_deg_without']:.1f}), max |Δf| "
            f"{m['max_freq_dev_hz']:.3f} Hz (without {m['max_freq_dev_hz_without']:.3f}), storage energy "
            f"{m['storage_energy_cost_MJ']:+.2f} MJ, {'stable' if m['stable'] else 'UNSTABLE'} "
            f"(without: {'stable' if m['stable_without'] else 'UNSTABLE'})")
