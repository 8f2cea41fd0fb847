"""Worker processes of histact's pools (the study's tasks, the evaluation, the report's
figures): forked by multiprocessing's single-threaded fork server, never by forking the calling
process (which may hold threads: BLAS, Dask, OpenSim, another pool drawing meanwhile), and
spawned fresh where the platform has no fork server (Windows, macOS' default)."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor


def fork_server_context():
    """The ``forkserver`` multiprocessing context where the platform has one, else ``spawn``."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def fork_server_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool of ``workers`` processes from :func:`fork_server_context`."""
    return ProcessPoolExecutor(workers, mp_context=fork_server_context())


__all__ = ["fork_server_context", "fork_server_pool"]
