"""The plant as the sequencer of link-impairment changes while a run goes (``links`` messages
on ``ctl/links``, e.g. from ``dess links set``). Pure: no Zenoh.

A request is validated against the graph when it comes (a bad one is refused, the caller
counts it); at the next step k the pending requests are confirmed: ``at_s`` is fixed (no
earlier than t_k; a request that came too late applies from t_k and is marked ``late``), the
changes of setpoint links (``to = "plant"``) go to the gate's Receiver, and the confirmation
(``origin = "plant"``, with ``at_k``) is what the caller publishes before meas(k): in full on
``ctl/links/confirmed`` and, to each agent whose links it changes, the changes of that agent's
links on ``ctl/links/<i>`` (:meth:`LinkSequencer.addressed`). Agents apply only these, so
every one of them switches at the same step, and none sees a change that is not its own."""
from __future__ import annotations

import math
from dataclasses import replace

from dess.config.errors import UsageError
from dess.runtime.links import PLANT, Receiver
from dess.runtime.links_config import changes_from_wire


class LinkSequencer:
    def __init__(self, run: str, graph, links_cfg, ids, gate, Ts_s: float, warn):
        self.run, self.graph, self.links_cfg = run, graph, links_cfg
        self.ids, self.gate, self.Ts_s, self.warn = list(ids), gate, Ts_s, warn
        self.pending: list[tuple[dict, list]] = []     # validated requests, not yet confirmed
        self.confirmed: list[dict] = []                # confirmed changes (for the summary)
        self._seen: set[str] = set()                   # request ids taken

    def request(self, msg: dict) -> str | None:
        """Take a decoded links message; the reason it is refused, or None."""
        if msg.get("origin") == "plant":             # only the plant confirms, on its own keys
            return "a request may not claim origin \"plant\""
        rid = msg.get("id")
        if rid is not None and rid in self._seen:    # requests are re-sent until confirmed
            return None
        try:
            changes = changes_from_wire(msg, self.graph)
        except UsageError as e:
            return str(e)
        if rid is not None:
            self._seen.add(rid)
        self.pending.append((msg, changes))
        return None

    def confirm(self, k: int) -> list[dict]:
        """The confirmations (links messages) of the pending requests, applied from step k."""
        Ts = self.Ts_s
        t = k * Ts
        msgs = []
        for msg, changes in self.pending:
            out = []
            for c in changes:
                late = c.at_s is not None and c.at_s < t - 1e-9
                at = t if (c.at_s is None or late) else c.at_s
                at_k = max(k, math.ceil(at / Ts - 1e-6))
                req = c.at_s
                c = replace(c, at_s=at)
                if any(c.targets(i, PLANT) for i in self.ids):
                    if self.gate.rx is None:
                        self.gate.rx = Receiver(self.links_cfg, PLANT, self.ids)
                    self.gate.rx.schedule(c)
                d = {**c.to_dict(), "at_k": at_k}
                out.append(d)
                self.confirmed.append({**d, "id": msg.get("id"), "confirmed_k": k,
                                       "requested_at_s": req, "late": late})
                if late:
                    self.warn("links-late", f"link change {c.link} for t={req} s came "
                                            f"at step {k}: applied from t={t:.4f} s")
            msgs.append({"run": self.run, "k": k, "t": t, "changes": out, "origin": "plant",
                         "id": msg.get("id")})
        self.pending = []
        return msgs

    def addressed(self, msg: dict) -> dict[int, dict]:
        """Agent i -> the confirmation ``msg`` cut to the changes of agent i's links (its own
        and its neighbours' measurements), for the agents it concerns."""
        changes = changes_from_wire(msg, self.graph)
        out = {}
        for i in self.ids:
            senders = [i, *self.graph.neighbours(i)]
            mine = [d for d, c in zip(msg["changes"], changes)
                    if any(c.targets(j, i) for j in senders)]
            if mine:
                out[i] = {**msg, "changes": mine}
        return out
