"""Where the points of a study are computed: in this process, a local process pool, or a Dask
distributed cluster (``dask scheduler`` / ``dask worker`` on any machines).

Each executor has one call, ``run(fn, jobs)``: an iterator of ``(index, result)`` in the order
the results finish. The function and its jobs are plain picklable data, so every executor
computes the same thing and the results are identical. Dask reschedules the tasks of a worker
that dies on the other workers (``distributed.scheduler.allowed-failures``), so none is lost.
"""
from __future__ import annotations

import re

from dess.config.errors import UsageError

CONNECT_TIMEOUT_S = 3.0
_ADDR_RE = re.compile(r"^(tcp|tls|inproc|ws|wss)://[^\s/]+(:\d+)?$")


class InProcess:
    """Computes one job after the other here (``--jobs 1``)."""
    name = "this process"          # "... in 29.5 s on this process"
    workers = 1

    def run(self, fn, jobs):
        for i, job in enumerate(jobs):
            yield i, fn(job)

    def close(self):
        pass


class LocalPool:
    """A pool of ``n`` worker processes on this machine."""

    def __init__(self, n: int):
        from concurrent.futures import ProcessPoolExecutor
        self.workers = n
        self.name = f"{n} local processes"
        self.ex = ProcessPoolExecutor(max_workers=n)

    def run(self, fn, jobs):
        from concurrent.futures import as_completed
        futs = {self.ex.submit(fn, job): i for i, job in enumerate(jobs)}
        try:
            for f in as_completed(futs):
                yield futs[f], f.result()
        finally:
            for f in futs:
                f.cancel()

    def close(self):
        self.ex.shutdown(wait=True, cancel_futures=True)


class DaskCluster:
    """A Dask distributed scheduler at ``address`` (tcp://HOST:8786) and its workers."""

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S):
        if not _ADDR_RE.match(address):
            raise UsageError(f"--scheduler is an address like tcp://HOST:8786, got {address!r}")
        try:
            from distributed import Client
        except ImportError:
            raise UsageError("--scheduler needs dask distributed: pip install 'dask[distributed]'") from None
        try:
            self.client = Client(address, timeout=timeout_s)
        except (OSError, TimeoutError) as e:
            raise UsageError(f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s "
                             f"({type(e).__name__})") from None
        try:                              # a scheduler without workers would wait for ever
            self.client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            self.client.close()
            raise UsageError(f"the Dask scheduler at {address} has no workers (start one: "
                             f"dask worker {address})") from None
        n = len(self.client.scheduler_info().get("workers", {}))
        self.workers = n
        self.name = f"Dask scheduler {address} ({n} worker{'s' if n != 1 else ''})"

    def check_code(self, version_fn) -> None:
        """UsageError unless every worker runs the code this process runs (``version_fn()``, a
        hash of the sources): a cached point's key names this code, so a worker on other code
        would file its results under the wrong version."""
        mine = version_fn()
        theirs = self.client.run(version_fn)
        bad = sorted(w for w, v in theirs.items() if v != mine)
        if bad:
            self.client.close()
            raise UsageError(f"{len(bad)} of {len(theirs)} Dask workers run other dess code than this one "
                             f"({bad[0]}: code version {theirs[bad[0]]}, here {mine}): install the same "
                             "version on every host")

    def run(self, fn, jobs):
        from distributed import as_completed
        futs = [self.client.submit(_on_worker, fn, job, pure=False, key=f"dess-point-{i}-{id(jobs)}")
                for i, job in enumerate(jobs)]
        index = {f.key: i for i, f in enumerate(futs)}
        try:
            for f in as_completed(futs):
                yield index[f.key], f.result()
        finally:
            self.client.cancel([f for f in futs if not f.done()])

    def close(self):
        self.client.close()


def _on_worker(fn, job):
    """``fn(job)`` on a Dask worker; its one-line error names the worker (a plug-in importable here
    but not there fails there, and the client's own wording would point at this host)."""
    try:
        return fn(job)
    except UsageError as e:
        from distributed import get_worker
        hint = ("; plug-ins must be importable on every worker (install the module there, or put it on the "
                "worker's PYTHONPATH)" if "no module named" in str(e) else "")
        raise UsageError(f"on Dask worker {get_worker().address}: {e}{hint}") from None


def make_executor(jobs: int = 1, scheduler: str | None = None, timeout_s: float = CONNECT_TIMEOUT_S):
    """The executor for ``--jobs N`` / ``--scheduler ADDR`` (the scheduler wins; it and a first
    worker must answer within ``timeout_s``)."""
    if scheduler:
        from dess.studies.study import code_version
        ex = DaskCluster(scheduler, timeout_s)
        ex.check_code(code_version)
        return ex
    return LocalPool(jobs) if jobs > 1 else InProcess()
