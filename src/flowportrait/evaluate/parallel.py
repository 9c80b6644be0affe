"""Where an evaluation's sequences run: in turn here, in local processes, or on a Dask cluster.

Every sequence is an independent job (its own detector, its own flow
backend), so running them side by side changes nothing in their results:
:func:`map_jobs` returns them as they finish, each with its index, and the
caller puts them back in the dataset's order before computing the metrics.

Each job runs on one core (OpenCV single-threaded), so ``workers`` is the
number of cores an evaluation uses. Local workers are fresh processes
(``forkserver``, ``spawn`` where there is none); a Dask cluster (``pip install 'flowportrait[dask]'``) needs
flowportrait installed on every worker and the dataset, and the field cache
to be shared, at the same paths on every machine.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Iterator, Sequence

from ..errors import FlowPortraitError, MissingOptionalDependency

__all__ = ["available_cores", "check_parallel", "map_jobs", "one_core"]


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_parallel(workers: int | None, scheduler: str | None) -> None:
    """Refuse a worker count below 1 and an empty scheduler address."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise FlowPortraitError(f"`workers` must be an int >= 1, got {workers!r}")
    if scheduler is not None and not str(scheduler).strip():
        raise FlowPortraitError("`scheduler` must be a Dask scheduler address (host:port) or 'local'")


class one_core:
    """Run a block with OpenCV single-threaded (restored afterwards)."""

    def __enter__(self):
        import cv2

        self._old = cv2.getNumThreads()
        cv2.setNumThreads(1)
        return self

    def __exit__(self, *exc) -> None:
        import cv2

        cv2.setNumThreads(self._old)


def _call_on_one_core(fn: Callable, args: tuple):
    with one_core():
        try:
            return fn(*args)
        except FlowPortraitError as exc:  # it goes back through pickle: keep its message whatever its class
            try:
                pickle.loads(pickle.dumps(exc))
            except Exception:
                raise FlowPortraitError(str(exc)) from None
            raise


def map_jobs(
    fn: Callable,
    jobs: Sequence[tuple],
    *,
    workers: int | None = 1,
    scheduler: str | None = None,
    sizes: Sequence[float] | None = None,
) -> Iterator[tuple[int, object]]:
    """``(index, fn(*jobs[index]))`` for every job, as they finish.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled by reference for other processes).
    jobs : sequence of tuple
        The arguments of each call.
    workers : int or None
        Local processes; 1 runs the jobs in turn in this process; None uses
        every core (:func:`available_cores`), at most one per job. With a
        ``scheduler`` of ``"local"``: the LocalCluster's worker processes.
    scheduler : str, optional
        A Dask scheduler address (``tcp://host:8786``) or ``"local"`` to start
        a LocalCluster; needs ``dask[distributed]``.
    sizes : sequence of float, optional
        Cost estimate per job (frames); the largest are started first, so
        that the last to finish are short.
    """
    check_parallel(workers, scheduler)
    n = len(jobs)
    order = list(range(n))
    if sizes is not None:
        order.sort(key=lambda i: -float(sizes[i]))
    if scheduler is not None:
        yield from _dask(fn, jobs, order, workers, str(scheduler).strip())
        return
    nproc = min(available_cores() if workers is None else workers, max(n, 1))
    if nproc <= 1:
        for i in range(n):
            yield i, _call_on_one_core(fn, jobs[i])
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=nproc, mp_context=_context()) as pool:
        futures = {pool.submit(_call_on_one_core, fn, jobs[i]): i for i in order}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


def _context():
    """Fresh worker processes forked from a server that has imported the package once (spawn elsewhere)."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():  # pragma: no cover - Windows
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["flowportrait.evaluate.runner", "cv2"])
    return ctx


def _dask(fn, jobs, order, workers, address) -> Iterator[tuple[int, object]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise MissingOptionalDependency("dask[distributed]", "evaluating on a Dask cluster (--scheduler)",
                                        "dask") from exc
    cluster = None
    if address == "local":
        n = workers or min(available_cores(), max(len(jobs), 1))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise FlowPortraitError(f"cannot reach the Dask scheduler at {address!r}: {exc}") from exc
    try:
        futures = {client.submit(_call_on_one_core, fn, jobs[i], pure=False, priority=-k): i
                   for k, i in enumerate(order)}
        for fut in as_completed(list(futures)):
            yield futures[fut], fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
