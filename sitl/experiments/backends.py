"""Where many independent jobs run (self-play episodes, gen-data scenes):
in this process, in a local process pool (the default), or as tasks on a
Ray cluster (`--backend ray [--address ADDR]`, the optional `ray` extra).

Every job is `fn(setup, *job)`, the setups shipped to each worker once.
`map_jobs` gives results back in job order, whatever the backend and
however many workers, so the same seed gives the same output anywhere;
`map_jobs_as_done` gives each as it finishes, for a table of experiments
that share the workers.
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
    ready: dict[int, object] = {}
    next_k = 0
    for k, res in map_jobs_as_done(fn, [setup], [(0, *job) for job in work], jobs, None, backend, address):
        ready[k] = res
        while next_k in ready:
            if progress:
                progress()
            yield ready.pop(next_k)
            next_k += 1


def map_jobs_as_done(fn: Callable, setups: Sequence, work: Sequence[tuple], jobs: int = 1, progress=None,
                     backend: str = "local", address: str | None = None) -> Iterator[tuple[int, object]]:
    """Yield (k, fn(setups[s], *rest)) for every job k = (s, *rest) of
    `work` as it finishes: jobs of several experiments share the workers,
    so none waits for another experiment's last job. Jobs are handed out
    in the order given (put the longest first)."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if backend != "ray" and address is not None:
        raise BackendError("--address is for --backend ray")
    setups = tuple(setups)
    if backend == "ray":
        runner = _ray_map(fn, setups, work, jobs, address)
    elif jobs <= 1:
        runner = ((k, fn(setups[job[0]], *job[1:])) for k, job in enumerate(work))
    else:
        runner = _pool_map(fn, setups, work, jobs)
    for res in runner:
        if progress:
            progress()
        yield res


def _pool_map(fn, setups, work, jobs):
    with mp.get_context("fork").Pool(jobs, initializer=_init_worker, initargs=(fn, setups)) as pool:
        # one job at a time per worker: the order given is the order run
        yield from pool.imap_unordered(_worker, enumerate(work), chunksize=1)


_WORKER: tuple | None = None


def _init_worker(fn, setups) -> None:
    global _WORKER
    _WORKER = (fn, setups)


def _worker(item):
    k, job = item
    fn, setups = _WORKER
    return k, fn(setups[job[0]], *job[1:])


# -- Ray ---------------------------------------------------------------------------------
def _ray_map(fn, setups, work, jobs, address):
    ray = _import_ray()
    started = _connect(ray, address, jobs)
    try:
        task = ray.remote(_ray_task)
        shared = [ray.put(s) for s in setups]
        pending = {task.remote(fn, shared[job[0]], job[1:]): k for k, job in enumerate(work)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                yield pending.pop(ref), ray.get(ref)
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
