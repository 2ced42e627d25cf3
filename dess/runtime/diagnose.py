"""Why a Zenoh client could not reach its hub, in one line: probed, not guessed.

Zenoh's own error is the same ``Unable to connect to any of [...]. Timeout!`` whatever went
wrong (measured, zenoh 1.10.2: nothing listening, a TLS certificate refused, a wrong
password). After such a failure :func:`why_unreachable` repeats the steps itself, from the
bottom up, and names the first that fails:

1. TCP: refused (nothing listens there), no answer (network, firewall), unknown host;
2. TLS (``tls/`` endpoints, with the configuration's CA and client certificate): the hub's
   certificate does not name the host connected to (verify_name_on_connect), is not signed by
   this run's CA, or the hub rejects the client's certificate (another run's, none);
3. else the transport is fine and the hub closed the session in Zenoh's handshake: with a
   user/password that is the hub refusing the credentials (the hub's log says which: a
   wrong password or a user not in its dictionary).

The probe opens one short connection per endpoint; the hub sees (and logs) it as one more
refused client.
"""
from __future__ import annotations

import json
import socket

from dess.runtime.endpoints import parse_endpoint


def _get(conf, key):
    try:
        return json.loads(conf.get_json(key))
    except Exception:
        return None


def _tcp(host: str, port: int, timeout_s: float):
    """A connected socket, or the one-line reason there is none."""
    try:
        return socket.create_connection((host, port), timeout=timeout_s), None
    except ConnectionRefusedError:
        return None, f"nothing listens at {host}:{port} (is the hub running there?)"
    except socket.gaierror:
        return None, f"unknown host {host!r}"
    except (TimeoutError, socket.timeout):
        return None, (f"no answer from {host}:{port} within {timeout_s:g} s (network down, "
                      f"a firewall, or the wrong address)")
    except OSError as e:
        return None, f"{host}:{port}: {e.strerror or e}"


def _tls(sock, host: str, conf, timeout_s: float) -> str | None:
    """The TLS handshake as this client's configuration does it; the reason it fails, or None."""
    import ssl
    ca = _get(conf, "transport/link/tls/root_ca_certificate")
    cert = _get(conf, "transport/link/tls/connect_certificate")
    key = _get(conf, "transport/link/tls/connect_private_key")
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = bool(_get(conf, "transport/link/tls/verify_name_on_connect")
                              is not False)
    try:
        if ca:
            ctx.load_verify_locations(ca)
        else:
            ctx.load_default_certs()
        if cert and key:
            ctx.load_cert_chain(cert, key)
    except (OSError, ssl.SSLError) as e:
        return f"cannot load this identity's TLS files: {e}"
    try:
        with ctx.wrap_socket(sock, server_hostname=host) as t:
            t.settimeout(min(timeout_s, 1.0))
            try:                    # TLS 1.3: a refused client certificate comes as an alert
                t.recv(1)           # on the first read; the hub, content, waits for Zenoh's
            except (TimeoutError, socket.timeout):
                return None
            except ssl.SSLError as e:
                return (f"the hub at {host} refuses this identity's certificate ({e.reason}: "
                        f"not signed by the hub's CA - another run's access folder?)")
            except OSError:
                return None
            try:
                t.unwrap()          # a clean close_notify: the hub logs no broken handshake
            except (OSError, ssl.SSLError):
                pass
    except ssl.SSLCertVerificationError as e:
        if getattr(e, "verify_code", None) == 62 or "match" in str(e.verify_message):
            return (f"the hub's certificate does not name {host} (verify_name_on_connect): "
                    f"give it with `dess access init --tls --tls-host {host}`, or connect "
                    f"to a name the certificate holds")
        return (f"the hub's certificate is not signed by this run's CA ({e.verify_message}): "
                f"the hub and this process use different access folders")
    except ssl.SSLError as e:
        if not cert:
            return f"the hub refused the TLS handshake ({e.reason}): no client certificate"
        return f"the hub refused the TLS handshake ({e.reason})"
    except OSError as e:
        return f"TLS handshake with {host} failed: {e.strerror or e}"
    return None


def why_unreachable(connect, conf, timeout_s: float = 2.0) -> str:
    """One line: why none of ``connect`` (endpoints) could be reached with ``conf`` (the
    client's ``zenoh.Config``)."""
    reasons = []
    for ep in connect:
        try:
            proto, host, port = parse_endpoint(ep)
        except Exception:
            continue
        if proto not in ("tcp", "tls"):
            reasons.append(f"{ep}: unreachable")
            continue
        sock, why = _tcp(host, port, timeout_s)
        if why is None and proto == "tls":
            why = _tls(sock, host, conf, timeout_s)
        elif sock is not None:
            sock.close()
        if why is None:
            user = _get(conf, "transport/auth/usrpwd/user")
            why = (f"the hub at {host}:{port} refuses these credentials (user {user!r}: a wrong "
                   f"password, or a user its dictionary does not hold)" if user else
                   f"the hub at {host}:{port} closed the session (does it want credentials? "
                   f"give --access FILE)")
        reasons.append(why)
    return "; ".join(dict.fromkeys(reasons)) or "no endpoint"
