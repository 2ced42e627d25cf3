"""The attack kinds of the timeline: ``link_attack``, ``sensor_attack``, ``agent_attack``.

Attacks act on what the controllers hear and send, not on the grid (``grid = False``: the grid
state is left as it is); :mod:`dess.runtime.attacks` applies them (the receiving side of the
links, as the impairments; a compromised agent's output). Here they are declared and checked.
Each has a window [t_s, until_s). docs/threat_model.md says which attack simulates which case.
"""
from __future__ import annotations

from dess.config.errors import UsageError
from dess.config.event_base import Event

_T_EPS = 1e-9            # as dess.config.events

LINK_MODES = ("bias", "scale", "ramp", "noise", "freeze", "replay", "delay", "jam")
AGENT_MODES = ("constant", "max", "min", "negate", "scale")
ATTACK_KINDS = ("link_attack", "sensor_attack", "agent_attack")
_UNITS = {"bias": "rad/s", "ramp": "rad/s per s", "noise": "rad/s (sigma)", "delay": "s",
          "replay": "s (window)", "constant": "pu"}


def attack_link(text) -> tuple:
    """``(j, i)`` of a link as an attack names it: "J-I" or "J->I" (agent I's view of J's
    speed), "*-I" (every link into I), "J-*" (every link out of J); None for "*"."""
    if isinstance(text, str):
        a, sep, b = text.replace("->", "-").partition("-")
        try:
            j = None if a.strip() == "*" else int(a)
            i = None if b.strip() == "*" else int(b)
            if sep and (j is not None or i is not None) and j != i:
                return j, i
        except ValueError:
            pass
    raise UsageError(f"link_attack link is written J-I (agent I's view of J's speed), *-I (all links into I) "
                     f"or J-* (all out of J), got {text!r}")


class _Attack(Event):
    """An attack window [t_s, until_s) (dess.runtime.attacks does what it says)."""
    grid = False
    MODES: tuple = LINK_MODES

    def check(self, case, sc, ctx):
        if self.mode not in self.MODES:
            raise UsageError(f"{self.kind}: unknown mode {self.mode!r} ({', '.join(self.MODES)})")
        if not self.until_s > self.t:
            raise UsageError(f"{self.kind} at {self.t:g} s: until_s ({self.until_s:g} s) must be after t_s")
        if self.mode in ("noise", "delay") and self.value < 0:
            raise UsageError(f"{self.kind} {self.mode}: value ({'sigma' if self.mode == 'noise' else 'delay s'}) "
                             f"must not be negative, got {self.value:g}")
        if self.mode == "replay" and not 0 < self.value <= self.t + _T_EPS:
            raise UsageError(f"{self.kind} replay: the window (value = {self.value:g} s) must be > 0 and no longer "
                             f"than the time before the attack ({self.t:g} s)")
        if getattr(self, "agent", None) is not None and not 1 <= self.agent <= case.n_gen:
            raise UsageError(f"{self.kind}: no agent {self.agent} in case {case.name} (agents are 1..{case.n_gen})")

    def apply(self, state, case):
        pass

    def _how(self) -> str:
        if self.mode in ("freeze", "jam", "max", "min", "negate"):
            return self.mode
        if self.mode == "scale":
            return f"scaled by {self.value:g}"
        return f"{self.mode} {self.value:g} {_UNITS.get(self.mode, '')}".rstrip()

    def window(self) -> tuple[float, float]:
        return float(self.t), float(self.until_s)


class LinkAttack(_Attack):
    """What agent i hears of j's speed on link j -> i is tampered with (a path an insider or a
    man in the middle controls)."""
    kind = "link_attack"
    KEYS = {"until_s": ("float", ...), "link": ("text", ...), "mode": ("text", ...),
            "value": ("float", 0.0), "seed": ("seed", 0)}

    def check(self, case, sc, ctx):
        attack_link(self.link)
        super().check(case, sc, ctx)

    def text(self):
        j, i = attack_link(self.link)
        return f"link {'*' if j is None else j}->{'*' if i is None else i} attacked ({self._how()}) until {self.until_s:g} s"


class SensorAttack(_Attack):
    """Agent i's own speed measurement is tampered with (the sensor or its path)."""
    kind = "sensor_attack"
    KEYS = {"until_s": ("float", ...), "agent": ("gen", ...), "mode": ("text", ...),
            "value": ("float", 0.0), "seed": ("seed", 0)}

    def text(self):
        return f"sensor of agent {self.agent} attacked ({self._how()}) until {self.until_s:g} s"


class AgentAttack(_Attack):
    """Agent i is compromised: within its own keys it sends another setpoint."""
    kind = "agent_attack"
    MODES = AGENT_MODES
    KEYS = {"until_s": ("float", ...), "agent": ("gen", ...), "mode": ("text", ...),
            "value": ("float", 0.0)}

    def text(self):
        return f"agent {self.agent} compromised (setpoint {self._how()}) until {self.until_s:g} s"
