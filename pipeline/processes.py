"""Worker processes of histact's pools (the study's tasks, the evaluation, the report's
figures): forked by multiprocessing's single-threaded fork server, never by forking the calling
process (which may hold threads: BLAS, Dask, OpenSim, another pool drawing meanwhile), and
spawned fresh where the platform has no fork server (Windows, macOS' default)."""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
import signal
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor

#: What a process drawing the report's figures imports before its first figure.
FIGURE_MODULES = (
    "histact.evaluation.report",
    "matplotlib.figure",
    "matplotlib.backends.backend_svg",
    "matplotlib.backends.backend_agg",
)
#: What the study's other pools, forked by the same fork server as its tasks, import: the
#: evaluation's workers (a trial's files read back: pandas for the tables, the model; a
#: study's trial tasks evaluate their trials too) and the report's figure workers
#: (matplotlib's figure and its SVG and PNG renderers), about 1.7 CPU s on this machine that
#: each of those workers would otherwise spend again.
LATER_POOL_MODULES = (
    "histact.evaluation.study_evaluation",
    "histact.model.osim",
    "histact.emg_bounds",
    "histact.io.sto",
    "pandas",
    *FIGURE_MODULES,
)
#: What a task that starts at the history or compare stage imports (a rerun after a change
#: of ``[history]`` only): the fork server preloads just these (and
#: :data:`LATER_POOL_MODULES`) when the first task to run starts there, not the modules of
#: IK, ID and SO (scipy.signal among them: about 2.2 CPU s of the server's start on this
#: machine). A later task that needs more imports it in its worker.
LATE_STAGE_MODULES = (
    "histact.study",
    "histact.history",
    "histact.plugins.kosterina2013",
    "histact.evaluation.compare",
    "histact.stages.history",
    "histact.stages.compare",
)
#: One BLAS/OpenMP thread per worker process (the workers already fill the CPUs): set for
#: the fork server and the workers it forks.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")
#: Pools started ahead by :func:`start_warm_pool`, not yet taken: (workers, pool).
_WARM: list[tuple[int, ProcessPoolExecutor]] = []


#: The fork server :func:`start_fork_server` started, until a pool takes the context
#: (:func:`fork_server_context`): {"pid": its process id}.
_EARLY: dict[str, int] = {}


def fork_server_context():
    """The ``forkserver`` multiprocessing context where the platform has one, else ``spawn``
    (for a pool: a fork server started early is then in use)."""
    _EARLY.clear()
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def start_fork_server(preload: Sequence[str], environment: Mapping[str, str]) -> bool:
    """Start multiprocessing's fork server now, importing ``preload``, with ``environment``'s
    variables set (where not set already) for it and the workers it forks, so that it
    imports while this process does other work (a rerun's checks of what it can reuse).
    Whether it was started: False where the platform has no fork server or it runs already
    (its preload then stays what it was)."""
    from multiprocessing import forkserver

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    server = forkserver._forkserver
    if getattr(server, "_forkserver_pid", None) is not None:
        return False
    with environment_defaults(environment):
        server.set_forkserver_preload(list(preload))
        server.ensure_running()  # spawns the server: it imports on its own
    _EARLY["pid"] = server._forkserver_pid
    return True


def stop_unused_fork_server() -> bool:
    """Stop the fork server :func:`start_fork_server` started when no pool took it (a rerun
    that reused everything): killed, not left importing after the command is done (it holds
    the command's output, which a pipe's reader waits for). Whether one was stopped."""
    from multiprocessing import forkserver

    pid = _EARLY.pop("pid", None)
    server = forkserver._forkserver
    if pid is None or getattr(server, "_forkserver_pid", None) != pid:
        return False
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    server._stop()  # reaps it and forgets it: a later pool starts a new one
    return True


@contextlib.contextmanager
def environment_defaults(values: Mapping[str, str]):
    """``values`` in this process's environment where not set already (for processes started
    meanwhile), the environment as it was afterwards."""
    saved = {name: os.environ.get(name) for name in values}
    try:
        for name, value in values.items():
            os.environ.setdefault(name, value)
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def start_rerun_fork_server() -> bool:
    """:func:`start_fork_server` for a study's rerun (its tasks start at history: the
    :data:`LATE_STAGE_MODULES` and :data:`LATER_POOL_MODULES`, one BLAS thread a worker), as
    soon as the command knows it reruns a study: the server imports while the command imports
    the study and checks what it can reuse."""
    return start_fork_server(
        (*LATE_STAGE_MODULES, *LATER_POOL_MODULES), dict.fromkeys(THREAD_VARIABLES, "1")
    )


def fork_server_pool(workers: int, modules: tuple[str, ...] = ()) -> ProcessPoolExecutor:
    """A process pool of ``workers`` processes from :func:`fork_server_context`; each process
    imports ``modules`` as it starts (its initializer), before its first task."""
    if not modules:
        return ProcessPoolExecutor(workers, mp_context=fork_server_context())
    return ProcessPoolExecutor(
        workers, mp_context=fork_server_context(), initializer=_warm_up, initargs=tuple(modules)
    )


def _warm_up(*names: str) -> None:
    """A worker's initializer: :func:`import_modules`, never breaking the pool (a module that
    does not import is imported, and fails, where a task needs it)."""
    try:
        import_modules(*names)
    except Exception:  # a warm-up only
        pass


def import_modules(*names: str) -> None:
    """Import ``names`` (a pool's warm-up task)."""
    for name in names:
        importlib.import_module(name)


def start_warm_pool(workers: int, modules: tuple[str, ...]) -> None:
    """Start a pool of ``workers`` processes now, each importing ``modules`` as it starts,
    for the next :func:`warm_pool` of this process to take: so that the processes start and
    import while something else finishes (the study's last trials), not after it. The
    imports are each process's initializer, not tasks: a task each could be taken twice by
    the first process up, leaving the second cold. The no-op tasks start the processes now
    (the pool spawns them on demand)."""
    pool = fork_server_pool(workers, tuple(modules))
    for _ in range(workers):
        pool.submit(import_modules)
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
    "LATER_POOL_MODULES",
    "LATE_STAGE_MODULES",
    "THREAD_VARIABLES",
    "close_warm_pools",
    "environment_defaults",
    "fork_server_context",
    "fork_server_pool",
    "import_modules",
    "start_fork_server",
    "start_rerun_fork_server",
    "start_warm_pool",
    "stop_unused_fork_server",
    "warm_pool",
]
