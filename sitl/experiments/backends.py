"""Where many independent jobs run (self-play episodes, gen-data scenes):
in this process, in a local process pool (the default), or as tasks on a
Ray cluster (`--backend ray [--address ADDR]`, the optional `ray` extra).

Every job is `fn(setup, *job)` with one setup shared by all; results come
back in job order whatever the backend and however many workers, so the
same seed gives the same output anywhere. Progress is reported as each
job is handed back (in order).
"""
from __future__ import annotations

import multiprocessing as mp
import socket
from typing import Callable, Iterator, Sequence

from ..errors import SitlError

BACKENDS = ("local", "ray")
CONNECT_TIMEOUT_S = 5.0


class BackendError(SitlError, ValueError):
    """A backend that cannot run here: named, with what to do about it."""


def map_jobs(fn: Callable, setup, work: Sequence[tuple], jobs: int = 1, progress=None,
             backend: str = "local", address: str | None = None) -> Iterator:
    """Yield fn(setup, *job) for every job, in job order (a result is held
    back only until those before it are in)."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend != "ray" and address is not None:
        raise BackendError("--address is for --backend ray")
    if backend == "ray":
        runner = _ray_map(fn, setup, work, jobs, address)
    elif jobs <= 1:
        runner = (fn(setup, *job) for job in work)
    else:
        runner = _pool_map(fn, setup, work, jobs)
    for res in runner:
        if progress:
            progress()
        yield res


def _pool_map(fn, setup, work, jobs):
    with mp.get_context("fork").Pool(jobs, initializer=_init_worker, initargs=(fn, setup)) as pool:
        yield from pool.imap(_worker, work)


_WORKER: tuple | None = None


def _init_worker(fn, setup) -> None:
    global _WORKER
    _WORKER = (fn, setup)


def _worker(job):
    fn, setup = _WORKER
    return fn(setup, *job)


# -- Ray ---------------------------------------------------------------------------------
def _ray_map(fn, setup, work, jobs, address):
    ray = _import_ray()
    started = _connect(ray, address, jobs)
    try:
        task = ray.remote(_ray_task)
        shared = ray.put(setup)
        pending = {task.remote(fn, shared, job): k for k, job in enumerate(work)}
        ready: dict[int, object] = {}
        next_k = 0
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                ready[pending.pop(ref)] = ray.get(ref)
            while next_k in ready:
                yield ready.pop(next_k)
                next_k += 1
    finally:
        if started:
            ray.shutdown()


def _ray_task(fn, setup, job):
    return fn(setup, *job)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BackendError("--backend ray needs Ray: pip install -e '.[ray]' (on this machine and on "
                           "every node of the cluster)") from None
    return ray


def _connect(ray, address: str | None, jobs: int) -> bool:
    """Join the cluster at `address` ("auto": the one running on this
    machine), or start a local Ray instance with `jobs` CPUs. True when this
    call started (or joined) Ray and must shut it down."""
    if ray.is_initialized():
        return False
    kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address is None:
        ray.init(num_cpus=max(jobs, 1), **kwargs)
        return True
    if address != "auto":
        _check_reachable(address)
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise BackendError(f"--address {address}: could not join a Ray cluster ({str(exc).splitlines()[0]})") from None
    return True


def _check_reachable(address: str) -> None:
    """Refuse an address nothing listens on within a few seconds (Ray itself
    would retry for minutes)."""
    text = address.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise BackendError(f"--address {address!r}: expected HOST:PORT (the cluster's head, e.g. 10.0.0.5:6379), "
                           "ray://HOST:PORT or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise BackendError(f"--address {address}: cannot reach a Ray cluster there within "
                           f"{CONNECT_TIMEOUT_S:g} s ({exc.strerror or exc})") from None
