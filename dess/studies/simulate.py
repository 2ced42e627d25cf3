"""The control loop, written once (design: "one loop, two transports").

    for k in steps:
        meas   = plant.measure()                 # per generator: d_omega, P_e, P_m at t_k
        inbox  = bus.deliver(meas, k)            # who receives what by step k
        P_s    = [agent.step(...) for agents]    # pure controller code (agents.core)
        plant.advance(P_s)                       # ZOH over [t_k, t_k + Ts)

``simulate`` runs it with the in-process bus; the distributed runtime runs the same Plant and
AgentCore objects in separate processes with a Zenoh bus.
"""
from __future__ import annotations

from agents.core import AgentCore
from plant_server.plant import SimResult, make_plant
from topology.for_case import graph_for

from dess.config.scenario import Scenario


class InProcessBus:
    """Delivers each generator's meas(k) to itself and to the agents that listen to it."""

    def __init__(self, graph, agent_ids):
        ids = set(agent_ids)
        self.subs = {i: [j for j in graph.neighbours(i) if j in ids] for i in agent_ids}
        # meas[i - 1] is generator i's (Plant.measure's order)
        self._idx = [(i, i - 1, [(j, j - 1) for j in nb]) for i, nb in self.subs.items()]

    def deliver(self, meas: list[dict], k: int) -> dict[int, tuple[dict, dict]]:
        out = {}
        for i, ii, nb in self._idx:           # plain loops: half the time of nested comprehensions
            heard = {}
            for j, jj in nb:
                heard[j] = meas[jj]
            out[i] = (meas[ii], heard)
        return out


class ImpairedBus:
    """In-process bus with link impairments (dess.runtime.links): the same receiver-side code as the
    Zenoh agent and plant processes. Also carries the setpoints agent -> plant. Changes
    (``[[change]]`` in the links file, or :meth:`schedule`) take effect at the first step with
    t >= at_s, exactly as in the agent and plant processes."""

    def __init__(self, graph, agent_ids, cfg, n_gen):
        from dess.runtime.links import PLANT, Receiver
        ids = sorted(agent_ids)
        self.subs = {i: [j for j in graph.neighbours(i) if j in set(ids)] for i in ids}
        self.rx = {i: Receiver(cfg, i, [i] + self.subs[i]) for i in ids}
        self.own: dict[int, dict] = {}
        self.plant_rx = Receiver(cfg, PLANT, ids)
        self.held = [0.0] * n_gen
        self.ids = ids

    def deliver(self, meas: list[dict], k: int):
        by_id = {m["i"]: m for m in meas}
        t = meas[0]["t"]
        out = {}
        for i, rx in self.rx.items():
            for j in rx.links:
                rx.offer(j, t, by_id[j])
            got = rx.release(t)
            own = got.pop(i, None)
            if own is not None and (i not in self.own or own["k"] >= self.own[i]["k"]):
                self.own[i] = own
            out[i] = (self.own.get(i), {j: got.get(j) for j in self.subs[i]})
        return out

    def collect(self, P_s: dict[int, float], k: int, t: float) -> list[float]:
        for i, p in P_s.items():
            self.plant_rx.offer(i, t, {"k": k, "P_s": p})
        for i, m in self.plant_rx.release(t).items():
            self.held[i - 1] = m["P_s"]
        return list(self.held)

    def schedule(self, changes) -> None:
        """Schedule ``dess.runtime.links.LinkChange`` s (at their ``at_s``; None: the next step)."""
        for c in changes:
            for rx in list(self.rx.values()) + [self.plant_rx]:
                rx.schedule(c)

    def stats(self) -> dict:
        out = {}
        for rx in list(self.rx.values()) + [self.plant_rx]:
            out.update(rx.stats())
        return out


def make_agents(sc: Scenario, graph=None, n_gen: int | None = None) -> dict[int, AgentCore]:
    """One AgentCore per generator 1..n_gen (default: the graph's agents, the case's)."""
    g = graph or graph_for(sc)
    ids = range(1, (n_gen or g.n) + 1)
    return {i: AgentCore(i, sc, [j for j in g.neighbours(i) if j <= n_gen]) for i in ids}


def simulate(sc: Scenario, stop_when_unstable: bool = False, case=None) -> SimResult:
    """Run the scenario in one process; returns the plain result object."""
    plant = make_plant(sc, case=case, stop_when_unstable=stop_when_unstable)
    graph = graph_for(sc, plant.case)
    agents = make_agents(sc, graph, plant.n_gen)
    order = sorted(agents)
    from dess.runtime.links_config import links_for_scenario
    cfg = links_for_scenario(sc, graph)
    if not cfg.impaired:                       # ideal links: the fast path
        bus = InProcessBus(graph, agents.keys())
        while not plant.done:
            k = plant.k
            inbox = bus.deliver(plant.measure(), k)
            plant.advance([agents[i].step(inbox[i][0], inbox[i][1], k)[0] for i in order])
        return _faults(plant.result(), agents)
    bus = ImpairedBus(graph, agents.keys(), cfg, plant.n_gen)
    while not plant.done:
        k, t = plant.k, plant.t
        inbox = bus.deliver(plant.measure(), k)
        P = {i: (agents[i].step(inbox[i][0], inbox[i][1], k)[0] if inbox[i][0] is not None else 0.0)
             for i in order}
        plant.advance(bus.collect(P, k, t))
    res = plant.result()
    res.link_stats = bus.stats()
    return _faults(res, agents)


def _faults(res, agents):
    """``res.controller_faults``: per agent the steps whose law raised or returned no finite
    number (the agent held its last output), and the first; empty when there were none."""
    res.controller_faults = {str(i): {"count": a.faults, "first": a.first_fault}
                             for i, a in sorted(agents.items()) if a.faults}
    return res
