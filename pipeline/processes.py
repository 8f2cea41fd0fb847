"""Worker processes of histact's pools (the study's tasks, the evaluation, the report's
figures): forked by multiprocessing's single-threaded fork server, never by forking the calling
process (which may hold threads: BLAS, Dask, OpenSim, another pool drawing meanwhile), and
spawned fresh where the platform has no fork server (Windows, macOS' default)."""

from __future__ import annotations

import importlib
import multiprocessing
from concurrent.futures import ProcessPoolExecutor

#: What a process drawing the report's figures imports before its first figure.
FIGURE_MODULES = (
    "histact.evaluation.report",
    "matplotlib.figure",
    "matplotlib.backends.backend_svg",
    "matplotlib.backends.backend_agg",
)
#: Pools started ahead by :func:`start_warm_pool`, not yet taken: (workers, pool).
_WARM: list[tuple[int, ProcessPoolExecutor]] = []


def fork_server_context():
    """The ``forkserver`` multiprocessing context where the platform has one, else ``spawn``."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def fork_server_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of ``workers`` processes from :func:`fork_server_context`."""
    return ProcessPoolExecutor(workers, mp_context=fork_server_context())


def import_modules(*names: str) -> None:
    """Import ``names`` (a pool's warm-up task)."""
    for name in names:
        importlib.import_module(name)


def start_warm_pool(workers: int, modules: tuple[str, ...]) -> None:
    """Start a pool of ``workers`` processes now, each importing ``modules`` (a task each),
    for the next :func:`warm_pool` of this process to take: so that the processes start and
    import while something else finishes (the study's last trials), not after it."""
    pool = fork_server_pool(workers)
    for _ in range(workers):
        pool.submit(import_modules, *modules)
    _WARM.append((workers, pool))


def warm_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of at least ``workers`` processes: one :func:`start_warm_pool` started (taken:
    the caller shuts it down), else a new :func:`fork_server_pool`."""
    for index, (size, pool) in enumerate(_WARM):
        if size >= workers:
            del _WARM[index]
            return pool
    return fork_server_pool(workers)


def close_warm_pools() -> None:
    """Shut down the pools started ahead that nothing took."""
    while _WARM:
        _WARM.pop()[1].shutdown(wait=False, cancel_futures=True)


__all__ = [
    "FIGURE_MODULES",
    "close_warm_pools",
    "fork_server_context",
    "fork_server_pool",
    "import_modules",
    "start_warm_pool",
    "warm_pool",
]
