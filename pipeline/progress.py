"""Progress bars on standard error (tqdm): counts, rate and ETA of a study and of long stages.

:func:`bar` gives a tqdm bar when a person is watching (standard error is a terminal and the
command was not run with ``-q``) and a silent stand-in otherwise, so a pipe, a log file, CI or a
notebook gets only the log lines. Bars are drawn only by the main thread of the main process and
never inside another bar (a study's trials, run in worker processes, draw none of their own).
While a bar is shown, the ``histact`` logger's console messages are written above it
(:func:`write`, ``tqdm.write``; the command line's console handler asks :func:`active`), so
bars and log lines do not overwrite each other. ``HISTACT_PROGRESS=1`` forces bars on
(``0``: off), whatever standard error is.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import threading
from collections.abc import Iterable, Iterator

_state = {"quiet": False, "depth": 0}


def set_quiet(quiet: bool) -> None:
    """``-q``: no bars (called by the command line's logging setup)."""
    _state["quiet"] = bool(quiet)


def enabled() -> bool:
    """Whether a bar is drawn now (module docstring)."""
    forced = os.environ.get("HISTACT_PROGRESS", "")
    if forced in ("0", "1"):
        wanted = forced == "1"
    else:
        stream = sys.stderr
        wanted = bool(getattr(stream, "isatty", lambda: False)()) and not _state["quiet"]
    return (
        wanted
        and _state["depth"] == 0
        and threading.current_thread() is threading.main_thread()
        and multiprocessing.parent_process() is None
    )


class _Silent:
    """What :func:`bar` yields when no bar is drawn: the same calls, doing nothing."""

    n = 0

    def update(self, count: int = 1) -> None:
        self.n += count

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        pass

    def set_description_str(self, text: str = "", refresh: bool = True) -> None:
        pass


@contextlib.contextmanager
def bar(total: int | None, description: str, unit: str = "it") -> Iterator:
    """A progress bar of ``total`` steps (``update(n)`` as they finish), or a silent stand-in
    (:func:`enabled`)."""
    if not enabled():
        yield _Silent()
        return
    from tqdm import tqdm

    _state["depth"] += 1
    try:
        with tqdm(
            total=total,
            desc=description,
            unit=unit,
            file=sys.stderr,
            dynamic_ncols=True,
            leave=True,
            smoothing=0.1,
        ) as shown:
            yield shown
    finally:
        _state["depth"] -= 1


def track(items: Iterable, total: int, description: str, unit: str = "") -> Iterator:
    """``items`` with a bar of ``total`` steps, advanced as each item's work is done (when the
    next one is asked for), the unit being the description's singular by default."""
    with bar(total, description, unit or description.rstrip("s")) as shown:
        for item in items:
            yield item
            shown.update()


def active() -> bool:
    """Whether a bar is on the screen now (log lines then go through :func:`write`)."""
    return _state["depth"] > 0


def write(text: str) -> None:
    """A line above the bar."""
    from tqdm import tqdm

    tqdm.write(text, file=sys.stderr)


__all__ = ["active", "bar", "enabled", "set_quiet", "track", "write"]
