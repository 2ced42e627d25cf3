"""The wire's field table: every message kind's fields, with type, required, range and
description (:data:`FIELDS`), and the bounds it uses. :mod:`dess.runtime.wire` re-exports all of
it and drives its decoder, its encoder and the JSON schemas from it (docs/protocol.md)."""
from __future__ import annotations

VERSION = 1
MAX_AGENTS = 10000              # sanity bound on agent ids when a receiver does not give n

KINDS = ("meas", "setpoint", "used", "status", "links", "config", "event", "ack")

# generous physical bounds: anything outside is a corrupted or hostile message
MAX_STEP = 2**31 - 1
MAX_T_S = 1.0e7                 # simulated seconds
MAX_D_OMEGA = 1.0e4             # rad/s (the nominal electrical speed is 377 rad/s)
MAX_P = 1.0e4                   # pu
MAX_ANGLE = 1.0e12              # rad: a diverging (unstable) run still reports its angles


# --------------------------------------------------------------------------- the table
# (name, type, required, lo, hi, description)

_COMMON = [
    ("v", "int", True, VERSION, VERSION, "wire format version"),
    ("run", "run", True, None, None, "run id"),
    ("k", "int", True, 0, MAX_STEP, "control step; t_k = k * Ts"),
    ("t", "float", True, 0.0, MAX_T_S, "simulated time of step k, s"),
]
_ID = ("i", "id", True, 1, MAX_AGENTS,
       "generator / agent id 1..N (the case's generators in its order; receivers check N)")

FIELDS: dict[str, list[tuple]] = {
    "meas": _COMMON + [
        _ID,
        ("d_omega", "float", True, -MAX_D_OMEGA, MAX_D_OMEGA,
         "rotor electrical speed deviation, rad/s"),
        ("P_e", "float", True, -MAX_P, MAX_P, "electrical power, pu on the storage base"),
        ("P_m", "float", True, -MAX_P, MAX_P, "mechanical power, pu on the storage base"),
        ("P_low", "float", False, -MAX_P, MAX_P, "storage's present lower limit, pu (-rating; 0 at soc_max)"),
        ("P_high", "float", False, -MAX_P, MAX_P, "storage's present upper limit, pu (rating; 0 at soc_min)"),
        ("P_s", "float", False, -MAX_P, MAX_P, "storage power delivered at t_k, pu (a device with states)"),
        ("soc", "float", False, 0.0, 1.0, "storage state of charge at t_k (finite energy)"),
        ("out", "bool", False, None, None,
         "the generator is out of service (a gen_trip event): d_omega, P_e, P_m are 0 and mean nothing; "
         "its agent sends no more setpoints, its neighbours take no value from it"),
        ("set", "map", False, None, None,
         "parameters a `set` event changed since the previous sample, name -> value (limit_frac or a "
         "controller parameter); on every generator's meas of the first sample at or after the event"),
    ],
    "setpoint": _COMMON + [
        _ID,
        ("P_s", "float", True, -MAX_P, MAX_P,
         "storage power setpoint for [t_k, t_k + Ts), pu on the storage base"),
        ("saturated", "bool", True, None, None, "the controller clipped P_s to its limit"),
        ("rejected", "int", False, 0, MAX_STEP, "bad messages this agent rejected so far"),
        ("faults", "int", False, 0, MAX_STEP,
         "steps whose controller law raised or returned no finite number so far (its last output held)"),
        ("used", "used", False, None, None,
         "generator id (string) -> step of its measurement used at step k, or nil (not "
         "used). Holds every neighbour and the agent's own id (its own measurement: k unless "
         "the own link is impaired; nil: none delivered yet, so the agent output P_s = 0)"),
    ],
    "used": _COMMON + [              # older logs: now the setpoint's ``used`` field
        _ID,
        ("used", "used", True, None, None,
         "as setpoint.used (a separate message in logs written before it moved there)"),
    ],
    "status": _COMMON + [
        ("misses", "int", True, 0, MAX_STEP, "setpoint deadline misses so far (all agents)"),
        ("clips", "int", True, 0, MAX_STEP, "setpoints clipped by the plant so far"),
        ("done", "bool", True, None, None, "the run has reached its final step"),
        ("events", "strlist", True, None, None, "scenario events applied in this step"),
        ("dead", "intlist", False, None, None, "agents currently not alive"),
        ("failsafe", "intlist", False, None, None, "agents whose setpoint is the failsafe"),
        ("mode", "str", False, None, None, "lockstep or realtime"),
        ("delta", "floatlist", False, -MAX_ANGLE, MAX_ANGLE,
         "rotor angles after step k (at t_(k+1)), rad, generator 1..N"),
        ("d_omega", "floatlist", False, -MAX_D_OMEGA, MAX_D_OMEGA,
         "rotor speed deviations after step k (at t_(k+1)), rad/s, generator 1..N"),
        ("spread_max", "float", False, 0.0, MAX_ANGLE,
         "largest rotor-angle spread (max - min) over the integration steps of "
         "[t_k, t_(k+1)], rad"),
        ("d_omega_max", "float", False, 0.0, MAX_D_OMEGA,
         "largest |d_omega| of any generator over the integration steps of [t_k, t_(k+1)], rad/s"),
        ("access", "map", False, None, None,
         "on the final status: what the hub's access control refused during the run - detail "
         "(drops, or identities with --count-acl-drops), total ACL drops, refused_sessions, "
         "refused_by_reason; the hub's limit drops oversized and rate_limited (total, "
         "by_identity: {identity: {key: n}}), unattributed_drops and log_lines (the lines of "
         "Zenoh's log the hub read for them); at detail identities also "
         "by_identity, by_action, withheld_egress of the ACL drops; {counted: false, why} where "
         "the hub cannot say (absent: not counted)"),
    ],
    "event": _COMMON + [             # k, t: the step during which the event takes effect
        ("kind", "str", True, None, None, "the event's kind: fault, clear, open, close, gen_trip, load, set, link_attack, sensor_attack, agent_attack"),
        ("at_s", "float", True, 0.0, MAX_T_S, "the event's time (s); the plant lands exactly on it"),
        ("text", "str", True, None, None, "the event in words, as the status events"),
        ("entry", "map", False, None, None,
         "the event as the scenario writes it ([[events]]: kind, t_s or after_clear_s, its keys)"),
    ],
    "links": _COMMON + [
        ("changes", "maplist", False, None, None,
         "impairment changes, one map each: link (\"j->i\", \"j<->i\", \"j->plant\" or "
         "\"all\"), settings as in a [[link]] entry (drop, delay_ms, jitter_ms, jitter_dist, "
         "ge, down), reset (bool), at_s (simulated time from which it applies; absent: the "
         "next step); from the plant also at_k (the step it applies at)"),
        ("origin", "str", False, None, None,
         "who sent it: \"cli\" (a request, e.g. dess links set) or \"plant\" (the plant's "
         "confirmation, the one agents apply; sent just before the step's measurements)"),
        ("id", "str", False, None, None, "request id, repeated in the plant's confirmation"),
    ],
    "config": _COMMON + [             # k = 0, t = 0: the configuration of the whole run
        ("scenario", "map", True, None, None,
         "the resolved scenario (dess.config.scenario.Scenario.to_dict()); the recorder writes it as "
         "the MCAP metadata record dess.scenario"),
        ("options", "map", False, None, None,
         "the plant's runtime options (mode, speed, deadline_ms, failsafe, failsafe_after, "
         "hub, agents): metadata record dess.run"),
        ("graph", "map", False, None, None,
         "the run's communication graph: name, agents (N: ids 1..N) and links, a list of [j, i] "
         "(agent i receives generator j's measurement), so an agent started by hand can take "
         "its neighbours from here"),
        ("versions", "map", False, None, None,
         "versions of the plant's software (dess, zenoh, python, git revision)"),
    ],
    # k: the newest plant step whose status (and the step's messages before it) the recorder
    # has written and flushed to its file; t: that step's simulated time
    "ack": _COMMON + [
        ("messages", "int", False, 0, 2**63 - 1, "messages written to the log so far"),
    ],
}
