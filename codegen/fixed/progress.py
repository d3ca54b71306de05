"""Progress of the fixed-point design, for whoever shows it.

The design (`codegen.fixed.design`) and the back end call `report(stage, done, total)` at each
step they can count; nothing happens unless a caller installed a reporter with
`reporting(callback)`. `terminal_bar()` is the reporter the CLI uses: a transient rich bar on
stderr that appears only once the work has run for `delay_s` (1 s) and only on a terminal, so a
design read from the disk cache, a pipe and the test suite show nothing.
"""

from __future__ import annotations

import threading
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Callable, Iterator

Reporter = Callable[[str, int, "int | None"], None]

_REPORTER: ContextVar[Reporter | None] = ContextVar("kappa_fixed_progress", default=None)

#: the bar appears after this long [s]
BAR_DELAY_S = 1.0


def report(stage: str, done: int, total: int | None = None) -> None:
    """Tell the installed reporter (if any) that `stage` is at done of total (None: unknown)."""
    callback = _REPORTER.get()
    if callback is not None:
        callback(stage, done, total)


@contextmanager
def reporting(callback: Reporter) -> Iterator[None]:
    """Send the `report` calls made inside the block to callback(stage, done, total)."""
    token = _REPORTER.set(callback)
    try:
        yield
    finally:
        _REPORTER.reset(token)


@contextmanager
def terminal_bar(label: str = "fixed-point design", delay_s: float = BAR_DELAY_S, console=None) -> Iterator[None]:
    """A transient rich progress bar on stderr (or `console`, a rich Console) for the `report`
    calls inside the block, shown only if the block runs longer than delay_s and the console is
    a terminal."""
    from rich.console import Console

    console = console or Console(stderr=True)
    if not console.is_terminal:
        yield
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                   console=console, transient=True)
    task = bar.add_task(label, total=None)
    lock = threading.Lock()
    state = {"shown": False, "over": False}

    def show() -> None:
        with lock:
            if not state["over"]:
                bar.start()
                state["shown"] = True

    def update(stage: str, done: int, total: int | None) -> None:
        bar.update(task, description=f"{label}: {stage}", completed=done, total=total)

    timer = threading.Timer(delay_s, show)
    timer.daemon = True
    timer.start()
    try:
        with reporting(update):
            yield
    finally:
        timer.cancel()
        with lock:
            state["over"] = True
            if state["shown"]:
                bar.stop()
