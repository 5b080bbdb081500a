"""Running independent jobs (trials, folds) on all cores, or on a Ray cluster, with a progress bar.

Every job carries everything it needs (its seed included), so the results do not depend on the number of workers
or the order in which they finish; callers sort results by job order.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from tqdm import tqdm

from phri_sim.errors import ConfigError, MissingDependencyError, PhriSimError

__all__ = ["BACKENDS", "MAX_WORKERS_PER_CORE", "check_backend", "default_workers", "imap_unordered", "ray_session"]

T = TypeVar("T")
R = TypeVar("R")
BACKENDS = ("local", "ray")

MAX_WORKERS_PER_CORE = 4
"""The cap on local worker processes per core (each holds a simulation and, for A, a training set)."""


def check_backend(backend: str, address: str | None = None, timeout_s: float = 5.0) -> None:
    """Refuse a backend that cannot run, before a caller deletes or writes anything for it.

    Args:
        backend: ``"local"`` or ``"ray"``.
        address: A Ray cluster's ``host:port`` (or ``ray://host:port``); None or ``auto`` for Ray's own choice.
        timeout_s: How long to wait for the cluster's port to answer, in [s].

    Raises:
        ConfigError: Unknown backend, Ray not installed, or the cluster's port does not answer.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    if backend != "ray":
        return
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ConfigError("the ray backend needs Ray: pip install 'phri-sim[ray]' (or pip install ray)") from None
    if address in (None, "", "auto", "local"):
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    host = host.removeprefix("[").removesuffix("]")  # an IPv6 address: [::1]:6379
    if not host or not port.isdigit():
        raise ConfigError(f"--address {address!r}: expected host:port (or ray://host:port)")
    # ray.init would retry an unreachable cluster for minutes; a plain connection answers in seconds.
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc}") from None


@contextlib.contextmanager
def ray_session(backend: str, address: str | None = None) -> Iterator[None]:
    """Ray started, or the cluster joined, for the block (nothing to do for the local backend), so that a caller can
    find out that Ray cannot run before it deletes or writes anything: :func:`check_backend` only knocks on a
    cluster's port, and Ray's own ``address="auto"`` is found out only by ``ray.init``. :func:`imap_unordered`
    inside the block uses this session; it is shut down at the end of the block.

    Raises:
        ConfigError: What :func:`check_backend` refuses, or Ray could not start or join the cluster (with the first
            line of Ray's reason).
    """
    check_backend(backend, address)
    if backend != "ray":
        yield
        return
    import ray

    if ray.is_initialized():
        yield
        return
    try:
        _ray_init(ray, address)
    except Exception as exc:  # Ray raises ConnectionError, RuntimeError or ValueError, by the address it is given
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        where = f" at {address}" if address else ""
        raise ConfigError(f"cannot start or join Ray{where}: {reason}") from None
    try:
        yield
    finally:
        ray.shutdown()


def _ray_init(ray, address: str | None) -> None:
    """``ray.init``, keeping this process's SIGTERM handler (Ray installs one that exits without a word)."""
    try:
        handler = signal.getsignal(signal.SIGTERM)
    except ValueError:  # not the main thread
        handler = None
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
    finally:
        if handler is not None:
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(signal.SIGTERM, handler)


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _init_pool_worker(initializer: Callable[[], Any] | None) -> None:
    """A local pool's worker: the process set-up, then ``initializer``."""
    # A forked worker inherits the parent's SIGTERM handler (run_experiment turns SIGTERM into an interrupt); here it
    # must just end the worker. And a worker must not outlive its parent (killed with SIGKILL, or by the OOM killer):
    # on Linux the kernel sends it SIGTERM when the parent dies.
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent()
    _both_initializers(initializer)


def _init_worker() -> None:
    # One BLAS/torch thread per process: the parallelism is across jobs.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _die_with_parent() -> None:
    """Ask the kernel to end this process when its parent dies (Linux: ``prctl(PR_SET_PDEATHSIG)``; else nothing)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # the parent died before the request was made
        os._exit(1)


def _progress(total: int, desc: str, unit: str, enabled: bool) -> tqdm:
    # Into a log file (make run > log) every redraw is a line: there, one every 30 s is enough to follow a long run.
    try:
        terminal = sys.stderr.isatty() or "ipykernel" in sys.modules  # a notebook's output redraws in place
    except (AttributeError, ValueError):  # a stream without isatty, or a closed one
        terminal = False
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        disable=not enabled,
        dynamic_ncols=True,
        file=sys.stderr,
        smoothing=0.1,
        mininterval=0.1 if terminal else 30.0,
    )


def imap_unordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    desc: str = "jobs",
    unit: str = "job",
    progress: bool = True,
    initializer: Callable[[], Any] | None = None,
) -> Iterator[tuple[int, R]]:
    """Apply ``fn`` to every item; yields ``(index, result)`` as jobs finish.

    Args:
        fn: A picklable (module-level) function.
        items: The jobs.
        workers: Processes for the local backend (default: all cores); 1 runs in this process.
        backend: ``"local"`` (a process pool) or ``"ray"`` (Ray tasks; ``address`` of an existing cluster, or a
            local Ray instance when None).
        desc, unit: Progress bar label and unit.
        progress: Show the progress bar (throughput and ETA) on stderr.
        initializer: Called once in each worker process before its first job.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    bar = _progress(len(items), desc, unit, progress)
    try:
        if backend == "ray":
            yield from _ray_map(fn, items, address, bar, initializer)
        elif workers == 1 or len(items) <= 1:
            if initializer is not None:
                initializer()
            for i, item in enumerate(items):
                yield i, fn(item)
                bar.update(1)
        else:
            yield from _pool_map(fn, items, workers, bar, initializer)
    finally:
        bar.close()


def _both_initializers(initializer: Callable[[], Any] | None) -> None:
    _init_worker()
    if initializer is not None:
        initializer()


def _pool_map(fn, items, workers, bar, initializer) -> Iterable[tuple[int, Any]]:
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(items)),
        mp_context=context,
        initializer=_init_pool_worker,
        initargs=(initializer,),
    )
    try:
        pending = {}
        queue = list(enumerate(items))
        queue.reverse()
        # Keep at most two jobs per worker in flight, so an interrupted run has little half-done work.
        while queue or pending:
            while queue and len(pending) < 2 * workers:
                i, item = queue.pop()
                pending[pool.submit(fn, item)] = i
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                i = pending.pop(future)
                result = future.result()
                yield i, result
                bar.update(1)
    except BrokenProcessPool:  # from a job's result or from the next submit: the pool is unusable either way
        _stop_workers(pool)
        raise PhriSimError(
            "a worker process died (killed, or out of memory?); what had finished is kept (a collection: finish it "
            "with --resume)"
        ) from None
    except BaseException:
        # An interrupt (Ctrl-C reaches the workers too; SIGTERM, turned into one by run_experiment, only this
        # process): the jobs in flight are abandoned, not waited for, so that the run stops now.
        _stop_workers(pool)
        raise
    pool.shutdown(wait=True)


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued jobs and end the worker processes now (an atomic writer killed mid-file leaves only a
    temporary file, which the next run removes)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # the executor has no public handle
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5.0)


def _ray_map(fn, items, address, bar, initializer) -> Iterable[tuple[int, Any]]:
    try:
        import ray
    except ImportError as exc:
        raise MissingDependencyError(
            "the ray backend needs Ray: pip install 'phri-sim[ray]' (or pip install ray)"
        ) from exc
    started_here = not ray.is_initialized()
    if started_here:
        _ray_init(ray, address)

    def job(item):
        _both_initializers(initializer)
        return fn(item)

    remote = ray.remote(job)
    try:
        refs = {remote.remote(item): i for i, item in enumerate(items)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                i = refs.pop(ref)
                yield i, ray.get(ref)
                bar.update(1)
    finally:
        if started_here:
            ray.shutdown()
