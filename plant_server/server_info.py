"""What the plant process tells about its run besides the grid's measurements: the graph as
the config message carries it, the software versions (with a plug-in law's spec and hash), what
the summary says was enforced, and the views of the plant's history the status reads
(:mod:`plant_server.server` publishes them)."""
from __future__ import annotations

from dess.runtime.versions import versions_metadata


def trace_rows(plant):
    """(rotor angles, speed deviations) of every integration row, as views of the plant's
    history arrays (rows x generators): the classical plant's and the detailed one's."""
    if hasattr(plant, "_d"):
        return plant._d, plant._w
    return plant._x[:, 0], plant._x[:, 1]


def security(transport, session, run: str) -> dict:
    """What the summary says was enforced: the plant's own configuration when it is the hub;
    as a client, what the hub answers (``dess router``), else that it is not known here."""
    sec = transport.security
    if transport.listen or sec.get("insecure"):
        return sec
    from dess.runtime.access import ask_hub_security
    hub = ask_hub_security(session, run)
    if hub is None:                    # a hub that does not answer (not a dess router)
        return {**sec, "acl": NOT_KNOWN, "enforced_by": "the hub (it does not say what)"}
    return {**sec, "acl": hub.get("acl"), "hub_auth": hub.get("auth"),
            "tls": sec.get("tls") or bool(hub.get("tls")), "enforced_by": "the hub",
            "hub_security": hub}


NOT_KNOWN = "hub not a dess router: not known"


def access_not_counted(security: dict, counting: bool) -> dict | None:
    """What the summary and the log's end record say in place of the hub's counts (ACL drops,
    limit drops, refused sessions) when there are none: why they are not known; None for an
    insecure run (no access control, nothing refused)."""
    if security.get("insecure"):
        return None
    if security.get("acl") == NOT_KNOWN:
        return {"counted": False, "why": NOT_KNOWN + " (it does not answer dess/<run>/hub/security)"}
    if security.get("enforced_by") == "the hub":
        return {"counted": False, "why": "the dess router does not count (--no-acl-count)"}
    if not counting:
        return {"counted": False, "why": "not counted (--no-acl-count)"}
    return None


def graph_message(g) -> dict:
    """The graph as the config message carries it (``graph``): name, agents, links [j, i]."""
    return {"name": g.name, "agents": g.n, "links": [[j, i] for j, i in sorted(g.links)]}


def versions(sc) -> dict:
    """The software versions, with a plug-in controller's spec, parameters and source hash
    (``controller``), so a recorder started by hand logs which law ran."""
    from agents.plugins import plugin_info
    v = versions_metadata()
    info = plugin_info(sc)
    if info is not None:
        v = {**v, "controller": info}
    return v
