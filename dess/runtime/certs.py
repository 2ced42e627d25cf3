"""Certificates of a run for Zenoh's TLS transport (multi-host): a per-run CA, the hub's
server certificate and one client certificate per identity (its common name = the role, so the
hub's ACL can also match ``cert_common_names``).

:func:`write_tls` writes, into a folder (0700, every file 0600): ``ca.pem`` (the root every
process verifies the other side with), ``hub.pem`` / ``hub.key`` (subject alternative names:
the hosts the clients connect to, by default 127.0.0.1 and localhost; Zenoh checks the name on
connect), ``<role>.pem`` / ``<role>.key`` (client authentication, for mutual TLS). The CA's
private key is never written: nobody can sign another certificate for this run later.

EC P-256 keys, valid from an hour ago for ``days`` days. With the ``cryptography`` package if
it is installed, else the ``openssl`` command; UsageError (one line) if neither is there.
"""
from __future__ import annotations

import ipaddress
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from dess.config.errors import UsageError
from dess.config.files import atomic_write_bytes

DEFAULT_HOSTS = ("127.0.0.1", "localhost")
DEFAULT_DAYS = 30


def _is_ip(h: str) -> bool:
    try:
        ipaddress.ip_address(h)
        return True
    except ValueError:
        return False


# a DNS name (RFC 1123 labels) - what a certificate's subject alternative name can hold
_DNS_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")


def check_host(h: str) -> str:
    """``h`` if it is an IP address or a DNS name (no port, no spaces), else UsageError."""
    name = str(h).strip()
    if _is_ip(name.strip("[]")):
        return name.strip("[]")
    if len(name) <= 253 and all(_DNS_LABEL.match(x) for x in name.rstrip(".").split(".")):
        return name
    hint = " (without the port)" if ":" in name and not _is_ip(name.strip("[]")) else ""
    raise UsageError(f"--tls-host {h!r} is not a host name or an IP address{hint}: "
                     f"e.g. hub.example.org or 10.77.0.1")


def write_tls(out, roles, hosts=DEFAULT_HOSTS, days: int = DEFAULT_DAYS) -> dict[str, Path]:
    """The run's certificates in ``out``: name -> path ("ca", "hub.pem", "hub.key",
    "<role>.pem", "<role>.key")."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    hosts = list(dict.fromkeys(h.strip("[]") for h in hosts if h))
    try:
        import cryptography  # noqa: F401
        files = _with_cryptography(list(roles), hosts, days)
    except ImportError:
        files = _with_openssl(list(roles), hosts, days)
    paths = {}
    for name, data in files.items():
        paths[name] = out / name
        atomic_write_bytes(paths[name], data, mode=0o600)
    paths["ca"] = paths.pop("ca.pem")
    return paths


# ------------------------------------------------------------------------ cryptography
def _with_cryptography(roles, hosts, days) -> dict[str, bytes]:
    import datetime as dt

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = dt.datetime.now(dt.timezone.utc)
    t0, t1 = now - dt.timedelta(hours=1), now + dt.timedelta(days=days)

    def name(cn):
        return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    def pem_key(k):
        return k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                               serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name("dess run CA")
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(t0).not_valid_after(t1)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False,
                                       False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    files = {"ca.pem": ca.public_bytes(serialization.Encoding.PEM)}

    def leaf(cn, eku, san=None):
        k = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder().subject_name(name(cn)).issuer_name(ca_name)
             .public_key(k.public_key()).serial_number(x509.random_serial_number())
             .not_valid_before(t0).not_valid_after(t1)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(x509.ExtendedKeyUsage([eku]), critical=False))
        if san:
            b = b.add_extension(x509.SubjectAlternativeName(san), critical=False)
        files[f"{cn}.pem"] = b.sign(ca_key, hashes.SHA256()).public_bytes(
            serialization.Encoding.PEM)
        files[f"{cn}.key"] = pem_key(k)

    san = [x509.IPAddress(ipaddress.ip_address(h)) if _is_ip(h) else x509.DNSName(h)
           for h in hosts]
    leaf("hub", ExtendedKeyUsageOID.SERVER_AUTH, san)
    for r in roles:
        leaf(r, ExtendedKeyUsageOID.CLIENT_AUTH)
    return files


# ------------------------------------------------------------------------ openssl CLI
def _with_openssl(roles, hosts, days) -> dict[str, bytes]:
    exe = shutil.which("openssl")
    if exe is None:
        raise UsageError("TLS certificates need the cryptography package (pip install "
                         "cryptography) or the openssl command; neither is installed")

    def run(*args, cwd):
        r = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
        if r.returncode != 0:
            raise UsageError(f"openssl {args[0]} failed: "
                             f"{(r.stderr.strip().splitlines() or ['?'])[-1][:200]}")

    with tempfile.TemporaryDirectory(prefix="dess-tls-") as d:
        ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
        run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", str(days),
            "-subj", "/CN=dess run CA", "-addext", "basicConstraints=critical,CA:TRUE,pathlen:0",
            "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
        san = ",".join(f"IP:{h}" if _is_ip(h) else f"DNS:{h}" for h in hosts)
        leaves = [("hub", "serverAuth", san)] + [(r, "clientAuth", None) for r in roles]
        for cn, eku, alt in leaves:
            Path(d, f"{cn}.ext").write_text("basicConstraints=critical,CA:FALSE\n"
                                            f"extendedKeyUsage={eku}\n"
                                            + (f"subjectAltName={alt}\n" if alt else ""))
            run("req", *ec, "-keyout", f"{cn}.key", "-out", f"{cn}.csr", "-subj", f"/CN={cn}",
                cwd=d)
            run("x509", "-req", "-in", f"{cn}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                "-CAcreateserial", "-out", f"{cn}.pem", "-days", str(days), "-extfile",
                f"{cn}.ext", cwd=d)
        names = ["ca.pem"] + [f"{cn}.{x}" for cn, _e, _a in leaves for x in ("pem", "key")]
        return {n: Path(d, n).read_bytes() for n in names}
