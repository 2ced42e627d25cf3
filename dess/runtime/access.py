"""Identities, credentials and access control of a run (Zenoh user/password + ACL).

Every process of a run has an identity (a Zenoh username):

    plant       the grid: publishes gen/*/meas, plant/status, plant/config, ctl/links/*
                (the confirmed changes: ctl/links/confirmed, and ctl/links/<i> those of
                agent i's links); reads agent/*/setpoint|used and ctl/links (requests);
                serves plant/config; reads recorder/ack; its token alive/plant; watches alive/**
    recorder    reads dess/<run>/**; asks plant/config; publishes recorder/ack (the steps it
                has written); its token alive/recorder
    agent-<i>   publishes only dess/<run>/agent/<i>/... and its token alive/agent/<i>; reads
                gen/<j>/meas of itself and the neighbours it receives from, ctl/links/<i>;
                watches alive/plant; asks plant/config (its run's scenario)
    links       ``dess links set``: publishes ctl/links (requests); reads
                ctl/links/confirmed and plant/status
    observer    the live view (``dess view --run``): reads dess/<run>/**, asks plant/config;
                publishes nothing, declares no token (read only)

Who sent a message is known from its key alone: the hub lets only one identity put on each
key (Zenoh's sample ``source_info`` and attachments are set by the sender and not checked by
the hub, so they prove nothing). Hence ``done`` counts only on ``plant/status``, link changes
an agent obeys only on ``ctl/links/<i>`` (the plant's), requests only on ``ctl/links``.
    launcher    ``dess run`` itself: reads plant/status; watches alive/**

The hub (the plant's session in ``dess run``, ``dess router`` otherwise) holds the user
dictionary and the ACL (``default_permission: deny``): it refuses a session without valid
credentials and drops every message an identity is not allowed to send or receive. Zenoh's ACL
acts only at the node that holds it, which is why every other process is a client of the hub.
Flows are seen from the hub: ``ingress`` is what a client sends, ``egress`` what the hub
forwards to it (its data, and the declarations it needs to know where its puts go).

Files (:func:`write_access_dir`, mode 0600): ``<role>.json5`` a complete Zenoh client
configuration per identity (the hub's connect endpoints + that identity's user/password; opens
with ``zenoh.Config.from_file``), ``hub.json5`` the hub's configuration (listen endpoints, the
dictionary, the ACL), ``users.txt`` the dictionary (``user:password`` a line).

Paths inside the files (the dictionary, the certificates) are written relative to the file's
own folder (``relative=True``, as ``dess access init`` does: copy the folder anywhere, on any
host) or absolute (``dess run``'s ``logs/<run>/access/``, read in place); :func:`load_access`
resolves relative ones against the file's folder. Zenoh itself resolves them against the
working directory: a program opening a file with ``zenoh.Config.from_file`` runs from that
folder or resolves them the same way (:data:`PATH_KEYS`).
"""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import atomic_write_bytes

HUB_USER = "hub"
# the configuration keys that hold a file path (resolved against the access file's folder)
PATH_KEYS = ("transport/auth/usrpwd/dictionary_file",
             "transport/link/tls/root_ca_certificate",
             "transport/link/tls/listen_certificate", "transport/link/tls/listen_private_key",
             "transport/link/tls/connect_certificate", "transport/link/tls/connect_private_key")
FIXED_ROLES = ("plant", "recorder", "links", "launcher", "observer")


def agent_role(i: int) -> str:
    return f"agent-{int(i)}"


def roles(ids) -> list[str]:
    """Every identity of a run with agents ``ids``."""
    return ["plant", "recorder", *(agent_role(i) for i in ids), "links", "launcher", "observer"]


def new_credentials(ids) -> dict[str, str]:
    """Fresh random passwords: role -> password (the hub's own under :data:`HUB_USER`)."""
    return {r: secrets.token_urlsafe(24) for r in [HUB_USER, *roles(ids)]}


# ---------------------------------------------------------------------------- permissions
# what a client does, as sets of key expressions; each becomes ACL rules for its subject
#   pub: put on it (ingress) + the hub tells it about subscribers there (egress)
#   sub: declare a subscriber (ingress) + receive puts (egress)
#   token: declare a liveliness token (ingress)
#   watch: liveliness subscriber / query (ingress) + receive tokens (egress)
#   ask: query (ingress) + the hub's queryables and replies (egress)
#   serve: declare a queryable, reply (ingress) + receive queries (egress)
_FLOWS = {
    "pub": [("ingress", ["put", "delete"]), ("egress", ["declare_subscriber"])],
    "sub": [("ingress", ["declare_subscriber"]), ("egress", ["put", "delete"])],
    "token": [("ingress", ["liveliness_token"])],
    "watch": [("ingress", ["declare_liveliness_subscriber", "liveliness_query"]),
              ("egress", ["liveliness_token"])],
    "ask": [("ingress", ["query"]), ("egress", ["declare_queryable", "reply"])],
    "serve": [("ingress", ["declare_queryable", "reply"]), ("egress", ["query"])],
}


def hub_security_key(run: str) -> str:
    """Where ``dess router`` answers what it enforces (JSON: auth, acl, tls, mtls, ...), so a
    plant that is its client says in its summary what the hub enforced, not what its own
    client file holds."""
    return f"dess/{run}/hub/security"


def hub_security_reply(query, security: dict) -> None:
    """A router's queryable callback: reply with its ``security`` as JSON."""
    try:
        query.reply(str(query.key_expr), json.dumps({**security, "hub": "dess router"}))
    except Exception:                  # noqa: BLE001 - a query whose session went away
        pass


def ask_hub_security(session, run: str, timeout_s: float = 2.0) -> dict | None:
    """The hub's answer on :func:`hub_security_key` (None: it does not say)."""
    try:
        for r in session.get(hub_security_key(run), timeout=timeout_s):
            if r.ok is not None:
                d = json.loads(r.ok.payload.to_bytes())
                if isinstance(d, dict):
                    return {k: d[k] for k in ("auth", "acl", "tls", "mtls", "insecure",
                                              "dictionary", "hub", "denials") if k in d}
    except Exception:                  # noqa: BLE001 - no answer is an answer
        pass
    return None


def permissions(run: str, role: str, neighbours: dict) -> dict[str, list[str]]:
    """What ``role`` may do in run ``run`` (``neighbours``: agent id -> the ids whose
    measurements it receives): action -> key expressions."""
    d = f"dess/{run}"
    if role == "plant":
        return {"pub": [f"{d}/gen/*/meas", f"{d}/plant/status", f"{d}/plant/config",
                        f"{d}/plant/event", f"{d}/ctl/links/*"],
                "sub": [f"{d}/agent/*/setpoint", f"{d}/agent/*/used", f"{d}/ctl/links",
                        f"{d}/recorder/ack"],
                "token": [f"{d}/alive/plant"], "watch": [f"{d}/alive/**"],
                "serve": [f"{d}/plant/config"],
                "ask": [hub_security_key(run)]}     # what the hub enforces (a router hub)
    if role == "recorder":
        return {"sub": [f"{d}/**"], "pub": [f"{d}/recorder/ack"], "token": [f"{d}/alive/recorder"],
                "watch": [f"{d}/alive/**"], "ask": [f"{d}/plant/config"]}
    if role == "links":
        return {"pub": [f"{d}/ctl/links"],
                "sub": [f"{d}/ctl/links/confirmed", f"{d}/plant/status"],
                "watch": [f"{d}/alive/plant"]}
    if role == "launcher":
        return {"sub": [f"{d}/plant/status"], "watch": [f"{d}/alive/**"]}
    if role == "observer":
        return {"sub": [f"{d}/**"], "ask": [f"{d}/plant/config"]}
    if role.startswith("agent-"):
        i = int(role.split("-", 1)[1])
        reads = [i, *sorted(set(neighbours.get(i, ())) - {i})]
        return {"pub": [f"{d}/agent/{i}/setpoint", f"{d}/agent/{i}/used"],
                "sub": [*(f"{d}/gen/{j}/meas" for j in reads), f"{d}/ctl/links/{i}"],
                "token": [f"{d}/alive/agent/{i}"], "watch": [f"{d}/alive/plant"],
                "ask": [f"{d}/plant/config"]}        # the run's scenario (an agent in any language)
    raise ValueError(f"unknown role {role!r}")


def acl(run: str, ids, neighbours: dict, tls: bool = False) -> dict:
    """The hub's ``access_control`` section: deny by default, each identity its rules
    (``tls``: an identity is its username *and* its certificate's common name)."""
    rules, subjects, policies = [], [], []
    for role in roles(ids):
        rids = []
        for action, keys in permissions(run, role, neighbours).items():
            for flow, messages in _FLOWS[action]:
                rid = f"{role}:{action}:{flow}"
                # a declaration is allowed if its key expression is inside the rule's: the
                # subscribers a publisher must hear of are wildcards (the plant's
                # agent/*/setpoint, the recorder's dess/<run>/**), so the existence of
                # subscribers in the run is visible to its publishers (never their data)
                ks = [f"dess/{run}/**"] if (action, flow) == ("pub", "egress") else keys
                rules.append({"id": rid, "permission": "allow", "flows": [flow],
                              "messages": messages, "key_exprs": list(ks)})
                rids.append(rid)
        subj = {"id": role, "usernames": [role]}
        if tls:                      # both must match (Zenoh ANDs a subject's fields)
            subj["cert_common_names"] = [role]
        subjects.append(subj)
        policies.append({"id": role, "rules": rids, "subjects": [role]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# ---------------------------------------------------------------------------- configurations
def client_config(role: str, password: str, connect, tls_dir: Path | None = None) -> dict:
    """A complete Zenoh client configuration for ``role`` (``zenoh.Config.from_json5``);
    ``tls_dir``: the run's certificates (:mod:`dess.runtime.certs`) - the hub is verified
    against the run's CA and the client shows its own certificate (mutual TLS)."""
    tr = {"auth": {"usrpwd": {"user": role, "password": password}}}
    if tls_dir is not None:
        tr["link"] = {"tls": {"root_ca_certificate": str(tls_dir / "ca.pem"),
                              "connect_certificate": str(tls_dir / f"{role}.pem"),
                              "connect_private_key": str(tls_dir / f"{role}.key"),
                              "enable_mtls": True, "verify_name_on_connect": True}}
    return {"mode": "client", "connect": {"endpoints": list(connect)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": tr}


# per-identity limits at the hub (each key below is put by one identity only, by the ACL, and
# Zenoh's interceptors act per incoming key): what one authorised client can make the hub pass on
# puts/s on each of its keys in lockstep. Zenoh's downsampling drops a put that follows the last
# one forwarded by less than 1/RATE_HZ, and two setpoints of one agent can be closer than the mean
# step: at 1000 Hz a 4-agent Kundur lockstep run (619 steps/s) lost 5-11 setpoints, each a 1-s
# deadline miss. 5000 Hz (0.2 ms) is below any step this machine's bare Zenoh loop reaches (0.75 ms).
RATE_HZ = 5000.0
LINKS_RATE_HZ = 50.0             # link-change requests/s (dess links set)
SIZE_LIMIT = 64 * 1024 + 4096    # bytes: wire.MAX_PAYLOAD and room for the message's framing


def limits(run: str, ids, rate_hz: float = RATE_HZ) -> dict:
    """The hub's ``downsampling`` (a rate limit per key of each client: a flood from one
    authorised agent reaches nobody faster than ``rate_hz``) and ``low_pass_filter`` (no put
    over SIZE_LIMIT passes the hub: a 10-MB payload reaches neither the plant nor the log).
    Also a ``qos`` network rule that changes nothing and only marks a put whose payload is over
    SIZE_LIMIT: Zenoh traces each message it matches ("Overwriting QoS for Put"), just before
    the size limit drops it, so :mod:`dess.runtime.acl_log` tells a size-limit drop from an ACL
    denial without the trace of every ACL decision (Zenoh's interceptors run in the order rate
    limit, ACL, qos, size limit; measured with zenoh 1.10.2)."""
    d = f"dess/{run}"
    rules = [{"key_expr": f"{d}/agent/{i}/{what}", "freq": float(rate_hz)}
             for i in ids for what in ("setpoint", "used")]
    rules += [{"key_expr": f"{d}/recorder/ack", "freq": float(rate_hz)},
              {"key_expr": f"{d}/ctl/links", "freq": LINKS_RATE_HZ}]
    return {"downsampling": [{"id": "dess-rate", "flows": ["ingress"], "messages": ["put"],
                              "rules": rules}],
            "low_pass_filter": [{"id": "dess-size", "flows": ["ingress"],
                                 "messages": ["put", "reply"], "key_exprs": [f"{d}/**"],
                                 "size_limit": SIZE_LIMIT}],
            "qos": {"network": [{"id": SIZE_MARK_ID, "flows": ["ingress"], "messages": ["put"],
                                 "key_exprs": [f"{d}/**"], "payload_size": f"{SIZE_LIMIT + 1}..",
                                 "overwrite": {}}]}}


SIZE_MARK_ID = "dess-size-mark"


def hub_config(run: str, ids, neighbours: dict, creds: dict, listen, dictionary: Path,
               tls_dir: Path | None = None, rate_hz: float = RATE_HZ) -> dict:
    """The hub's configuration: router mode, ``listen``, the user dictionary, the ACL, the
    per-identity rate and size limits (:func:`limits`); ``tls_dir``: its certificate, and
    every client must show one of the run's CA (mTLS)."""
    tr = {"auth": {"usrpwd": {"user": HUB_USER, "password": creds[HUB_USER],
                              "dictionary_file": str(dictionary)}}}
    if tls_dir is not None:
        tr["link"] = {"tls": {"root_ca_certificate": str(tls_dir / "ca.pem"),
                              "listen_certificate": str(tls_dir / "hub.pem"),
                              "listen_private_key": str(tls_dir / "hub.key"),
                              "enable_mtls": True, "close_link_on_expiration": True}}
    return {"mode": "router", "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": tr,
            "access_control": acl(run, ids, neighbours, tls=tls_dir is not None),
            **limits(run, ids, rate_hz)}


def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, readable by its owner only (0600)."""
    atomic_write_bytes(path, text.encode("utf-8"), mode=0o600)


def write_access_dir(out: Path, run: str, ids, neighbours: dict, connect, listen,
                     creds: dict | None = None, hub_dir=None, tls: bool = False,
                     tls_hosts=None, relative: bool = False, rate_hz: float = RATE_HZ) -> dict[str, Path]:
    """Write the run's access files into ``out`` (created 0700): role -> path, with "hub"
    and "users" for the hub's configuration and its dictionary (``hub_dir``: ``out`` as
    the hub sees it, e.g. inside a container; default ``out`` itself). ``tls``: also the
    run's certificates in ``out/tls/`` (for ``tls_hosts``: the names / addresses the clients
    reach the hub at, besides those of the ``connect`` endpoints, 127.0.0.1 and localhost),
    named in every file; with ``hub_dir`` the folder must be mounted there in every
    container. ``relative``: the paths inside the files relative to ``out`` (no ``hub_dir``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    creds = creds or new_credentials(ids)
    _write_private(out / "users.txt", "".join(f"{r}:{creds[r]}\n" for r in roles(ids)))
    base = Path(hub_dir) if hub_dir else Path(".") if relative else out.resolve()
    dictionary = base / "users.txt"
    paths = {"users": out / "users.txt"}
    tls_dir = None
    if tls:
        from dess.runtime.certs import DEFAULT_HOSTS, write_tls
        from dess.runtime.endpoints import parse_endpoint
        hosts = [*(tls_hosts or ()), *(parse_endpoint(e)[1] for e in connect), *DEFAULT_HOSTS]
        paths["tls"] = write_tls(out / "tls", roles(ids), hosts)["ca"].parent
        tls_dir = base / "tls"
    for r in roles(ids):
        paths[r] = out / f"{r}.json5"
        _write_private(paths[r], json.dumps(client_config(r, creds[r], connect, tls_dir),
                                            indent=2) + "\n")
    paths["hub"] = out / "hub.json5"
    _write_private(paths["hub"], json.dumps(
        hub_config(run, ids, neighbours, creds, listen, dictionary, tls_dir, rate_hz),
        indent=2) + "\n")
    return paths


def load_access(path) -> "object":
    """``zenoh.Config.from_file(path)`` with the relative paths inside resolved against the
    file's folder; UsageError (one line) if unreadable, malformed, or a file it names is
    missing (which file, and where it was looked for)."""
    import zenoh
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"cannot read access file {p}: no such file")
    try:
        conf = zenoh.Config.from_file(str(p))
    except zenoh.ZError as e:
        msg = " ".join(str(e).split(" at /")[0].split())
        raise UsageError(f"bad access file {p}: {msg[:200]}") from None
    for key in PATH_KEYS:
        try:
            v = json.loads(conf.get_json(key))
        except Exception:
            continue
        if not isinstance(v, str) or not v:
            continue
        f = Path(v) if Path(v).is_absolute() else p.resolve().parent / v
        if not f.is_file():
            where = "" if Path(v).is_absolute() else f" (relative to the file's folder)"
            raise UsageError(f"access file {p}: {key.rsplit('/', 1)[1]} {v}{where}: no such "
                             f"file {f}")
        conf.insert_json5(key, json.dumps(str(f)))
    return conf


def access_summary(conf) -> dict:
    """What an access configuration says about security: {user, acl, listen/connect}."""
    def get(key):
        try:
            return json.loads(conf.get_json(key))
        except Exception:
            return None
    acl_on = bool((get("access_control") or {}).get("enabled"))
    return {"auth": get("transport/auth/usrpwd/user") is not None,
            "user": get("transport/auth/usrpwd/user"),
            "dictionary": get("transport/auth/usrpwd/dictionary_file") is not None,
            "acl": acl_on,
            "tls": get("transport/link/tls/root_ca_certificate") is not None,
            "mtls": bool(get("transport/link/tls/enable_mtls"))}
