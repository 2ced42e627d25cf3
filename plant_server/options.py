"""The plant process's options (``dess plant``, and what ``dess run`` hands to it), checked
once before anything starts."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from dess.config.errors import UsageError
from dess.runtime.transport import TransportOptions
from dess.runtime.wire import run_id_arg
from plant_server.gate import DEFAULT_FAILSAFE_AFTER, FAILSAFES

DEFAULT_DEADLINE_MS = 1000.0        # lockstep: only a frozen agent ever meets it
DEFAULT_RT_DEADLINE_FRAC = 0.75     # real time: fraction of the (wall) period
DEFAULT_WAIT_AGENTS_S = 30.0


def check_options(deadline_ms, failsafe, failsafe_after, realtime, speed, wait_agents_s):
    """UsageError (one line) for a bad value of the plant's timing and failure options."""
    if failsafe not in FAILSAFES:
        raise UsageError(f"--failsafe must be hold or zero, got {failsafe!r}")
    if not isinstance(failsafe_after, int) or failsafe_after < 1:
        raise UsageError(f"--failsafe-after must be a whole number >= 1, got {failsafe_after!r}")
    if deadline_ms is not None and not (math.isfinite(deadline_ms) and deadline_ms > 0):
        raise UsageError(f"--deadline-ms must be > 0, got {deadline_ms!r}")
    if not (math.isfinite(speed) and speed > 0):
        raise UsageError(f"--speed must be > 0, got {speed!r}")
    if speed != 1.0 and not realtime:      # was ignored without a word: lockstep has no wall clock to pace to
        raise UsageError(f"--speed {speed:g} paces a real-time run: give --realtime too (a lockstep run goes "
                         f"as fast as its processes answer)")
    if not (math.isfinite(wait_agents_s) and wait_agents_s > 0):
        raise UsageError(f"--wait-agents must be > 0 s, got {wait_agents_s!r}")


@dataclass
class PlantOptions:
    """What the plant process needs besides the scenario."""
    run: str
    transport: TransportOptions = field(default_factory=TransportOptions)
    deadline_ms: float | None = None
    failsafe: str = "hold"
    failsafe_after: int = DEFAULT_FAILSAFE_AFTER
    realtime: bool = False
    speed: float = 1.0
    wait_agents_s: float = DEFAULT_WAIT_AGENTS_S
    wait_recorder: bool = False
    out_dir: str | None = None          # default logs/<run>
    progress: bool = False
    ready_file: str | None = None
    count_acl_drops: bool = True        # the hub's ACL drops and refused sessions (acl_log)
    acl_detail: str = "drops"           # how much of them (acl_log.DETAILS; --count-acl-drops: identities)

    def check(self) -> "PlantOptions":
        run_id_arg(self.run)
        check_options(self.deadline_ms, self.failsafe, self.failsafe_after, self.realtime,
                      self.speed, self.wait_agents_s)
        return self

    @property
    def mode(self) -> str:
        return "realtime" if self.realtime else "lockstep"

    def deadline_s(self, period_s: float) -> float:
        """The wall-clock wait for setpoints per step (``period_s``: the wall period)."""
        if self.realtime:
            frac = DEFAULT_RT_DEADLINE_FRAC * period_s
            return min(self.deadline_ms / 1e3, 0.95 * period_s) if self.deadline_ms else frac
        return (self.deadline_ms or DEFAULT_DEADLINE_MS) / 1e3


def run_record(opts: PlantOptions, hub: str | None, agents) -> dict:
    """The run's runtime options as the metadata record ``dess.run`` holds them (written by
    ``dess run``, and sent by the plant in its config message)."""
    return {"run": opts.run, "mode": opts.mode, "speed": opts.speed,
            "deadline_ms": opts.deadline_ms, "failsafe": opts.failsafe,
            "failsafe_after": opts.failsafe_after, "hub": hub, "agents": list(agents)}
