"""The study's task runner (histact.study._Runner) and the pools started ahead
(histact.processes): the order in which a process pool's workers take waiting tasks, a warm
pool handed to the next caller, and a fork server started early."""

from __future__ import annotations

import math
import subprocess
import sys
import time

from histact import processes
from histact.study import _Runner


def test_a_freed_worker_takes_the_waiting_task_of_highest_priority():
    """One worker, busy with a first task: tasks submitted meanwhile run by priority (then in
    submission order), not in the order they came (longest trials first, issue 11)."""
    with _Runner("process", 1, "", True) as runner:
        runner.submit(time.sleep, 0.5)  # the worker is busy with this one
        for seconds, priority in ((0.01, 1.0), (0.02, 3.0), (0.03, 2.0), (0.04, 3.0)):
            runner.submit(time.sleep, seconds, priority=priority)
        assert runner.idle_workers == 0 and runner.busy
        finished = list(runner.completed())
        assert not runner.busy and runner.idle_workers == 1
    assert [error for *_, error, _ in finished] == [None] * 5
    started = sorted(finished, key=lambda item: item[4]["began_unix"])
    assert [args[0] for _, args, *_ in started] == [0.5, 0.02, 0.04, 0.03, 0.01]
    assert all(w["began_unix"] <= w["ended_unix"] for *_, w in finished)


def test_default_priority_keeps_the_submission_order():
    with _Runner("process", 1, "", True) as runner:
        for seconds in (0.05, 0.01, 0.03, 0.02):
            runner.submit(time.sleep, seconds, priority=math.inf)
        finished = list(runner.completed())
    started = sorted(finished, key=lambda item: item[4]["began_unix"])
    assert [args[0] for _, args, *_ in started] == [0.05, 0.01, 0.03, 0.02]


def test_a_warm_pool_is_taken_once_with_its_modules_imported():
    loaded = "'email.mime.text' in __import__('sys').modules"
    processes.start_warm_pool(2, ("email.mime.text",))
    try:
        pool = processes.warm_pool(2)
        with pool:
            assert all(pool.map(eval, [loaded] * 4))
        with processes.warm_pool(2) as fresh:  # none left: a new pool, nothing imported ahead
            assert fresh is not pool and not fresh.submit(eval, loaded).result()
        processes.start_warm_pool(1, ())
        with processes.warm_pool(2) as larger:  # too small a warm pool is not taken
            assert larger.submit(eval, "1 + 1").result() == 2
        assert len(processes._WARM) == 1
    finally:
        processes.close_warm_pools()
    assert processes._WARM == []


def test_a_fork_server_started_early_gives_its_workers_one_blas_thread():
    """processes.start_fork_server (a rerun's, started before the study's modules are
    imported): the server's workers get the environment it was started with, this process
    keeps its own, and a second start leaves the running server alone; one that no pool took
    is stopped (a rerun with nothing to run: not left importing, holding the command's
    output), one a pool took is not, and a pool after a stop starts a new server."""
    code = (
        "import os\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from multiprocessing import forkserver\n"
        "from histact.processes import fork_server_context, start_fork_server, "
        "stop_unused_fork_server\n"
        "os.environ.pop('OMP_NUM_THREADS', None)\n"
        "assert start_fork_server(['json'], {'OMP_NUM_THREADS': '1'})\n"
        "assert 'OMP_NUM_THREADS' not in os.environ\n"
        "first = forkserver._forkserver._forkserver_pid\n"
        "assert first is not None\n"
        "assert not start_fork_server(['json'], {'OMP_NUM_THREADS': '4'})\n"
        "assert stop_unused_fork_server() and forkserver._forkserver._forkserver_pid is None\n"
        "assert not stop_unused_fork_server()\n"
        "assert start_fork_server(['json'], {'OMP_NUM_THREADS': '1'})\n"
        "with ProcessPoolExecutor(1, mp_context=fork_server_context()) as pool:\n"
        "    print(pool.submit(os.getenv, 'OMP_NUM_THREADS').result())\n"
        "assert not stop_unused_fork_server()  # taken by the pool\n"
        "print(forkserver._forkserver._forkserver_pid not in (None, first))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["1", "True"]
