"""The base of an event kind of the timeline (:mod:`dess.config.events` holds the grid's kinds,
:mod:`dess.config.attack_events` the attacks)."""
from __future__ import annotations


class Event:
    """One entry of the timeline. ``KEYS``: this kind's own keys; every kind also takes ``t_s``
    or ``after_clear_s`` and an optional ``name`` (for study axes)."""
    kind = ""
    KEYS: dict = {}
    grid = True          # acts on the grid state (apply); False: on the control's communication

    def __init__(self, **values):
        self.values = values                  # checked, as written (t_s / after_clear_s / name too)
        self.t = values.get("t_s")            # resolved by timeline()

    def __getattr__(self, key):
        try:
            return self.__dict__["values"][key]
        except KeyError:
            raise AttributeError(key) from None

    def __eq__(self, other):
        return type(self) is type(other) and self.values == other.values and self.t == other.t

    def __repr__(self):
        return f"{type(self).__name__}(t={self.t}, {self.values})"

    def as_dict(self) -> dict:
        return {"kind": self.kind, **self.values}

    def check(self, case, sc, ctx: dict) -> None:
        """UsageError unless the elements this event names exist in ``case`` (``ctx``: what the
        caller knows besides, e.g. ``controller_params``)."""

    def apply(self, state: GridState, case) -> None:
        raise NotImplementedError

    def text(self) -> str:
        raise NotImplementedError

    # the element this event acts on (two events of one element at one instant contradict)
    def element(self):
        return None
