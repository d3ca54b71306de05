"""Progress lines on stderr for the steps of a command that take longer than a second.

    with step("kappa build", "building the firmware (avr-gcc)"):
        firmware.build(...)

prints nothing if the step is over within `AFTER_S`; otherwise `kappa build: building the
firmware (avr-gcc) ...` once it has taken that long, then `... done in 12.4 s` when it ends, and
`... still running (60 s)` every `EVERY_S` in between. A quick step stays quiet, a slow one is
never silent. stderr only: stdout stays the command's result (one JSON object with --json).
`Phases` does the same for a sequence of steps, each ending where the next begins.

The lines are shown when stderr is a terminal; `KAPPA_PROGRESS=1` shows them in a log or a
pipe too, `KAPPA_PROGRESS=0` never.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from contextlib import contextmanager
from typing import Iterator

__all__ = ["step", "Phases", "enabled", "AFTER_S", "EVERY_S", "ENV"]

ENV = "KAPPA_PROGRESS"

AFTER_S = 1.0     # a step shorter than this prints nothing
EVERY_S = 30.0    # a long step says it is still running this often


def enabled() -> bool:
    """Progress lines wanted: $KAPPA_PROGRESS if set (1 or 0), else whether stderr is a terminal."""
    setting = os.environ.get(ENV, "").strip()
    if setting:
        return setting not in ("0", "no", "false", "off")
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def _say(text: str) -> None:
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):   # stderr closed: progress is not worth failing for
        pass


class _Step:
    def __init__(self, prefix: str, text: str) -> None:
        self.prefix, self.text = prefix, text
        self.start = time.monotonic()
        self.shown = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True, name=f"progress: {text}")
        if enabled():
            self._thread.start()

    def _watch(self) -> None:
        if self._stop.wait(AFTER_S):
            return
        self.shown = True
        _say(f"{self.prefix}: {self.text} ...")
        while not self._stop.wait(EVERY_S):
            _say(f"{self.prefix}: {self.text}: still running ({time.monotonic() - self.start:.0f} s)")

    def end(self, ok: bool = True) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if self.shown:
            took = time.monotonic() - self.start
            _say(f"{self.prefix}: {self.text}: {'done' if ok else 'stopped'} in {took:.1f} s")


@contextmanager
def step(prefix: str, text: str) -> Iterator[None]:
    """A step of a command (see the module doc); `prefix` is the command, e.g. 'kappa build'."""
    s = _Step(prefix, text)
    try:
        yield
    except BaseException:
        s.end(ok=False)
        raise
    s.end()


class Phases:
    """Consecutive steps without nesting: `begin(text)` ends the previous one; `end()` the last."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self._current: _Step | None = None

    def begin(self, text: str) -> None:
        self.end()
        self._current = _Step(self.prefix, text)

    def end(self) -> None:
        if self._current is not None:
            self._current.end()
            self._current = None

    def __enter__(self) -> "Phases":
        return self

    def __exit__(self, *exc: object) -> None:
        if self._current is not None:
            self._current.end(ok=exc[0] is None)
            self._current = None
