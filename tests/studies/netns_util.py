"""A small network lab out of Linux network namespaces, for ``test_netns.py``.

Topology (one namespace per machine)::

    ns <p>-hub:   bridge <p>br 192.0.2.1/24      dess router (tcp/192.0.2.1:7447), plant, recorder
                   |-- <p>h1  ==veth==  <p>a1  192.0.2.11/24   ns <p>-a1: agent 1
                   |-- <p>h2  ==veth==  <p>a2  192.0.2.12/24   ns <p>-a2: agent 2
                   ...                                          ...
                   `-- <p>h10 ==veth==  <p>a10 192.0.2.20/24   ns <p>-a10: agent 10

Every agent has its own network stack and its own link, like a separate machine: its link can
be cut (``ip link set down`` on the hub-side port) or made lossy (``iptables -m statistic`` in
the agent's namespace) without touching any other agent; agents are Zenoh clients of the hub,
so neighbour traffic crosses two veths. Both ends of every veth pair are created directly
inside the lab's namespaces and iptables rules exist only there: nothing is added to the host's
own namespace, and deleting the namespaces removes everything. Addresses are TEST-NET-1
(192.0.2.0/24, RFC 5737), reachable only inside the lab.

Namespace names carry the creating process id (``dessnt<pid>x<n>-...``) so a lab left behind by
a killed test run is recognised and removed by :func:`sweep_stale` next time.
"""
from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

NET = "192.0.2"
HUB_IP = f"{NET}.1"
PREFIX = "dessnt"
_NAME_RE = re.compile(rf"^{PREFIX}(\d+)x\d+-")
_counter = [0]


def agent_ip(i: int) -> str:
    return f"{NET}.{10 + i}"


def _run(argv, check=True, timeout=10.0) -> subprocess.CompletedProcess:
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({r.returncode}): "
                           f"{(r.stderr or r.stdout).strip()}")
    return r


def list_netns() -> list[str]:
    r = _run(["ip", "netns", "list"], check=False)
    return [line.split()[0] for line in r.stdout.splitlines() if line.strip()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale() -> list[str]:
    """Delete lab namespaces whose creating process is gone (a SIGKILLed earlier run)."""
    gone = []
    for ns in list_netns():
        m = _NAME_RE.match(ns)
        if m and int(m[1]) != os.getpid() and not _pid_alive(int(m[1])):
            if _run(["ip", "netns", "del", ns], check=False).returncode == 0:
                gone.append(ns)
    return gone


# ------------------------------------------------------------------------------ capabilities
def _probe_iptables(ns: str) -> tuple[str | None, str]:
    """The first iptables binary whose ``-m statistic`` DROP rule works in namespace ``ns``.

    nft first (Debian's default; the kernel here has nf_tables), legacy (x_tables) second;
    called by explicit name, so the host's update-alternatives setting does not matter."""
    tried = []
    for name in ("iptables-nft", "iptables-legacy", "iptables"):
        exe = shutil.which(name)
        if exe is None:
            continue
        rule = ["-o", "lo", "-p", "udp", "--dport", "9", "-m", "statistic", "--mode",
                "random", "--probability", "0.5", "-j", "DROP"]
        r = _run(["ip", "netns", "exec", ns, exe, "-w", "-A", "OUTPUT", *rule], check=False)
        if r.returncode == 0:
            _run(["ip", "netns", "exec", ns, exe, "-w", "-F", "OUTPUT"], check=False)
            return exe, ""
        tried.append(f"{name}: {(r.stderr or r.stdout).strip().splitlines()[-1:]}")
    if not tried:
        return None, "iptables is not installed (apt-get install -y iptables)"
    return None, "no working iptables backend in this kernel: " + "; ".join(tried)


def skip_reason() -> tuple[str | None, str | None]:
    """``(reason to skip or None, iptables binary or None)``."""
    if not sys.platform.startswith("linux"):
        return "network namespaces need Linux", None
    if os.geteuid() != 0:
        return "network namespaces need root (ip netns add)", None
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed", None
    sweep_stale()
    ns = f"{PREFIX}{os.getpid()}x0-probe"
    try:
        r = _run(["ip", "netns", "add", ns], check=False)
    except (OSError, subprocess.SubprocessError) as e:
        return f"ip netns add failed: {e}", None
    if r.returncode != 0:
        return f"network namespaces not permitted: ip netns add: {r.stderr.strip()}", None
    try:
        r = _run(["ip", "-n", ns, "link", "add", f"{PREFIX}pb", "type", "bridge"], check=False)
        if r.returncode != 0:
            return f"cannot create a bridge in a namespace: {r.stderr.strip()}", None
        exe, why = _probe_iptables(ns)
        if exe is None:
            return why, None
        return None, exe
    finally:
        _run(["ip", "netns", "del", ns], check=False)


# ------------------------------------------------------------------------------ processes
_PR_SET_PDEATHSIG = 1


def _pdeathsig():                                   # runs in the child before exec
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except Exception:
        pass


class Proc:
    def __init__(self, name: str, popen: subprocess.Popen, log_path: Path, log_file):
        self.name, self.popen, self.log_path, self._log = name, popen, log_path, log_file
        self.pid = popen.pid

    def poll(self):
        return self.popen.poll()

    def wait(self, timeout: float):
        try:
            return self.popen.wait(timeout=max(0.0, timeout))
        except subprocess.TimeoutExpired:
            return None

    def signal(self, sig):
        if self.popen.poll() is None:
            try:
                os.killpg(self.pid, sig)        # its own process group (start_new_session)
            except (ProcessLookupError, PermissionError):
                pass

    def text(self) -> str:
        try:
            self._log.flush()
        except Exception:
            pass
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def close(self):
        try:
            self._log.close()
        except Exception:
            pass


# ------------------------------------------------------------------------------ the lab
class NetLab:
    """Hub namespace with a bridge plus one namespace per agent (see the module docstring).

    Use as a context manager, or call :meth:`close` (idempotent) from a finalizer: it stops
    every process the lab started, deletes every namespace it created and checks that they
    are gone."""

    def __init__(self, agent_ids, iptables: str, log_dir: Path):
        _counter[0] += 1
        self.p = f"{PREFIX}{os.getpid()}x{_counter[0]}"
        self.tag = f"dn{os.getpid() % 100000:05d}{_counter[0] % 10}"   # iface prefix, 8 chars
        self.iptables = iptables
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.hub_ns = f"{self.p}-hub"
        self.ids = list(agent_ids)
        self.agent_ns = {i: f"{self.p}-a{i}" for i in self.ids}
        self.namespaces: list[str] = []
        self.procs: list[Proc] = []
        self.closed = False
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # -- names
    def br(self) -> str:
        return f"{self.tag}br"

    def hub_port(self, i: int) -> str:             # hub-side end ("switch port") of agent i
        return f"{self.tag}h{i}"

    def agent_if(self, i: int) -> str:             # agent-side end, in the agent's namespace
        return f"{self.tag}a{i}"

    def _ns_add(self, ns: str):
        _run(["ip", "netns", "add", ns])
        self.namespaces.append(ns)
        _run(["ip", "-n", ns, "link", "set", "lo", "up"])

    def _build(self):
        hub = self.hub_ns
        self._ns_add(hub)
        _run(["ip", "-n", hub, "link", "add", self.br(), "type", "bridge"])
        _run(["ip", "-n", hub, "addr", "add", f"{HUB_IP}/24", "dev", self.br()])
        _run(["ip", "-n", hub, "link", "set", self.br(), "up"])
        for i in self.ids:
            ns = self.agent_ns[i]
            self._ns_add(ns)
            _run(["ip", "link", "add", self.hub_port(i), "netns", hub, "type", "veth",
                  "peer", "name", self.agent_if(i), "netns", ns])
            _run(["ip", "-n", hub, "link", "set", self.hub_port(i), "master", self.br()])
            _run(["ip", "-n", hub, "link", "set", self.hub_port(i), "up"])
            _run(["ip", "-n", ns, "addr", "add", f"{agent_ip(i)}/24", "dev", self.agent_if(i)])
            _run(["ip", "-n", ns, "link", "set", self.agent_if(i), "up"])

    # -- processes
    def start(self, name: str, ns: str, argv, env=None, cwd=None) -> Proc:
        log_path = self.log_dir / f"{name}.log"
        f = open(log_path, "wb")
        popen = subprocess.Popen(["ip", "netns", "exec", ns, *map(str, argv)],
                                 stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT,
                                 env=env, cwd=cwd, start_new_session=True,
                                 preexec_fn=_pdeathsig, close_fds=True)
        p = Proc(name, popen, log_path, f)
        self.procs.append(p)
        return p

    def stop_all(self, grace: float = 3.0):
        live = [p for p in self.procs if p.poll() is None]
        for p in live:
            p.signal(signal.SIGTERM)
        t_end = time.monotonic() + grace
        for p in live:
            p.wait(t_end - time.monotonic())
        for p in self.procs:
            if p.poll() is None:
                p.signal(signal.SIGKILL)
                p.wait(2.0)
            p.close()

    # -- impairments
    def cut(self, i: int):
        """Agent i's link down (its switch port on the hub's bridge)."""
        _run(["ip", "-n", self.hub_ns, "link", "set", self.hub_port(i), "down"])

    def restore(self, i: int):
        _run(["ip", "-n", self.hub_ns, "link", "set", self.hub_port(i), "up"])

    def ipt(self, i: int, *args, check=True) -> subprocess.CompletedProcess:
        return _run(["ip", "netns", "exec", self.agent_ns[i], self.iptables, "-w", *args],
                    check=check)

    def drop(self, i: int, p: float):
        """Drop each packet on agent i's link with probability p, both directions."""
        dev = self.agent_if(i)
        stat = ["-m", "statistic", "--mode", "random", "--probability", f"{p:.6f}", "-j", "DROP"]
        self.ipt(i, "-A", "INPUT", "-i", dev, *stat)
        self.ipt(i, "-A", "OUTPUT", "-o", dev, *stat)

    def clear(self, i: int):
        self.ipt(i, "-F", "INPUT")
        self.ipt(i, "-F", "OUTPUT")

    def dropped(self, i: int) -> dict[str, int]:
        """Packets dropped so far by the DROP rules on agent i's link, per chain."""
        out = {}
        for chain in ("INPUT", "OUTPUT"):
            r = self.ipt(i, "-L", chain, "-v", "-n", "-x", check=False)
            n = 0
            for line in r.stdout.splitlines():
                parts = line.split()
                if len(parts) > 2 and parts[2] == "DROP" and parts[0].isdigit():
                    n += int(parts[0])
            out[chain] = n
        return out

    def link_stats(self, i: int) -> dict[str, int]:
        """tx/rx packet counters of agent i's interface (proof the traffic used the veth)."""
        base = f"/sys/class/net/{self.agent_if(i)}/statistics"
        r = _run(["ip", "netns", "exec", self.agent_ns[i], "cat", f"{base}/rx_packets",
                  f"{base}/tx_packets"], check=False)
        vals = r.stdout.split()
        if len(vals) != 2:
            return {}
        return {"rx_packets": int(vals[0]), "tx_packets": int(vals[1])}

    def tcp_established(self, i: int, ip: str = HUB_IP, port: int = 7447) -> int:
        """Number of ESTABLISHED TCP connections from agent i's namespace to ip:port
        (``/proc/net/tcp`` shows the namespace of the process reading it)."""
        r = _run(["ip", "netns", "exec", self.agent_ns[i], "cat", "/proc/net/tcp"], check=False)
        a, b, c, d = (int(x) for x in ip.split("."))
        want = f"{d:02X}{c:02X}{b:02X}{a:02X}:{port:04X}"
        n = 0
        for line in r.stdout.splitlines()[1:]:
            f = line.split()
            if len(f) > 3 and f[2] == want and f[3] == "01":
                n += 1
        return n

    def wait_connected(self, ids, timeout: float = 20.0, port: int = 7447):
        """Until every agent in ids has its TCP connection to the hub (or TimeoutError)."""
        t_end = time.monotonic() + timeout
        todo = set(ids)
        while todo:
            todo = {i for i in todo if self.tcp_established(i, HUB_IP, port) == 0}
            if not todo:
                return
            dead = [p.name for p in self.procs if p.poll() is not None]
            if time.monotonic() > t_end or dead:
                raise TimeoutError(f"agents {sorted(todo)} not connected to the hub "
                                   f"(exited: {dead})\n" + self.tails())
            time.sleep(0.05)

    def tails(self, n: int = 6) -> str:
        """The last lines of every process log (for assertion messages)."""
        out = []
        for p in self.procs:
            lines = [l for l in p.text().replace("\r", "\n").splitlines() if l.strip()]
            out.append(f"--- {p.name} (rc {p.poll()}):\n" + "\n".join(lines[-n:]))
        return "\n".join(out)

    # -- teardown
    def close(self) -> list[str]:
        """Stop the processes, delete the namespaces; returns namespaces still present."""
        if self.closed:
            return []
        self.closed = True
        try:
            self.stop_all()
        finally:
            for ns in reversed(self.namespaces):
                _run(["ip", "netns", "del", ns], check=False)
        left = [ns for ns in list_netns() if ns in self.namespaces]
        r = _run(["ip", "-o", "link", "show"], check=False)      # nothing ever in the host ns
        left += [l.split(":")[1].strip() for l in r.stdout.splitlines()
                 if len(l.split(":")) > 1 and l.split(":")[1].strip().startswith(self.tag)]
        return left

    def __enter__(self) -> "NetLab":
        return self

    def __exit__(self, *exc):
        self.close()
