"""Where the variants run: a local process pool (default) or Ray tasks. Both call :func:`run_variant`.

Each engine calls ``on_result(row)`` in the driver as each run finishes, in completion order. Every run is
self-contained (own run id, own free loopback port, own key namespace), so any number can share a machine.

- ``local``: a ``ProcessPoolExecutor`` (spawn context: no Zenoh or thread state inherited from the driver)
  with ``workers`` processes, by default the cores this process may use. A worker that dies outright (a
  crash in native code) breaks the pool; the variants then in flight are retried, each in a process of its
  own, so that only the variant that kills its worker fails.
- ``ray``: one Ray task per variant (``num_cpus=1``, no automatic retries), at most ``workers`` in flight
  (default: the cluster's CPUs). ``ray.init()`` starts a local Ray instance, or ``address`` joins a cluster
  (``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``); a Ray already initialised by the caller is used as it
  is and left running. On a cluster, every node needs this package (and its FMU build) installed, and the run
  logs stay on the node that ran the task unless ``out`` is on a shared file system; the rows come back to
  the driver either way.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from cosim.sweep.runner import failed_row, run_variant
from cosim.sweep.variants import Variant

OnResult = Callable[[dict[str, Any]], None]
ENGINES = ("local", "ray")
WORKER_DIED = "the worker process died while flying this variant (a crash in native code?)"


def default_workers() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _worker_init() -> None:
    """Pool processes ignore Ctrl-C (the terminal sends it to the whole process group): the driver decides, and
    stops the runs in flight with SIGTERM, which a master handles cleanly."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_pids(pool: ProcessPoolExecutor) -> list[int]:
    return [p.pid for p in (getattr(pool, "_processes", None) or {}).values() if p.pid is not None]


def _terminate(pids: list[int]) -> None:
    """SIGTERM the pool's processes: each master then stops its controllers and closes its log cleanly."""
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)


def run_local(variants: Sequence[Variant], out_dir: str, workers: int | None, on_result: OnResult) -> None:
    if not variants:
        return
    ctx = multiprocessing.get_context("spawn")
    n = max(1, min(workers or default_workers(), len(variants)))
    suspects: list[Variant] = []
    pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
    try:
        futures: dict[Future[dict[str, Any]], Variant] = {pool.submit(run_variant, v, out_dir): v for v in variants}
        for future in as_completed(futures):
            variant = futures[future]
            try:
                row = future.result()
            except BrokenProcessPool:
                suspects.append(variant)
                continue
            except Exception as exc:  # e.g. the row could not be pickled back
                row = failed_row(variant, f"{type(exc).__name__}: {exc}")
            on_result(row)
    except BaseException:
        pids = _pool_pids(pool)
        pool.shutdown(wait=False, cancel_futures=True)
        _terminate(pids)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    if suspects:
        _retry_isolated(suspects, out_dir, n, ctx, on_result)


def _retry_isolated(variants: list[Variant], out_dir: str, n: int, ctx: Any, on_result: OnResult) -> None:
    """Each variant in a single-use process of its own: a crash now only takes that variant down."""

    def one(variant: Variant) -> dict[str, Any]:
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init) as pool:
            try:
                return pool.submit(run_variant, variant, out_dir).result()
            except BrokenProcessPool:
                return failed_row(variant, WORKER_DIED)

    with ThreadPoolExecutor(max_workers=n) as threads:
        for future in as_completed([threads.submit(one, v) for v in variants]):
            on_result(future.result())


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def run_ray(variants: Sequence[Variant], out_dir: str, workers: int | None, address: str | None,
            on_result: OnResult) -> None:
    import ray

    started = False
    if not ray.is_initialized():
        options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                   "logging_level": logging.WARNING}
        if address is not None:
            ray.init(address=address, **options)
        else:
            ray.init(num_cpus=workers or default_workers(), **options)
        started = True
    try:
        if not variants:
            return
        window = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        task = ray.remote(num_cpus=1, max_retries=0)(run_variant)
        queue = list(variants)
        in_flight: dict[Any, Variant] = {}
        try:
            while queue or in_flight:
                while queue and len(in_flight) < window:
                    variant = queue.pop(0)
                    in_flight[task.remote(variant, out_dir)] = variant
                done, _ = ray.wait(list(in_flight), num_returns=1)
                for ref in done:
                    variant = in_flight.pop(ref)
                    try:
                        row = ray.get(ref)
                    except Exception as exc:  # the worker died, the task was cancelled, …
                        row = failed_row(variant, f"ray: {type(exc).__name__}: {exc}")
                    on_result(row)
        except BaseException:
            for ref in in_flight:
                with contextlib.suppress(Exception):
                    ray.cancel(ref)
            raise
    finally:
        if started:
            ray.shutdown()


def run_engine(engine: str, variants: Sequence[Variant], out_dir: str, workers: int | None, address: str | None,
               on_result: OnResult) -> None:
    if engine == "local":
        if address is not None:
            raise ValueError("--address is only for --engine ray")
        run_local(variants, out_dir, workers, on_result)
    elif engine == "ray":
        run_ray(variants, out_dir, workers, address, on_result)
    else:
        raise ValueError(f"unknown engine {engine!r} (choose from {', '.join(ENGINES)})")
