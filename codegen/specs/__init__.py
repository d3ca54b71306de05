"""Built-in plant specs, and loading a user's spec from a Python file.

A spec module defines `build() -> PlantSpec`. Built-ins are addressed by module name
(`lever_arm`, `damped_pendulum`); anything else is taken as a path to a `.py` file.

A spec file is Python code and runs with the user's rights: loading one is running it. What
`load_spec` adds is that a careless spec fails with one line naming the file rather than a
traceback, a silent exit or a hang: every exception and `SystemExit` raised while the file runs
or `build()` builds becomes a SpecError, and both run under a deadline (`spec_timeout`). It is a
guard against mistakes, not a sandbox.
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib
import importlib.util
import math
import os
import signal
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, TypeVar

from kappa.codegen.errors import SpecError
from kappa.codegen.spec import PlantSpec

DEFAULT_SPEC = "lever_arm"
BUILTIN_SPECS = ("lever_arm", "damped_pendulum")

#: seconds a spec file may take to run and build (the built-ins take well under one);
#: the environment variable KAPPA_SPEC_TIMEOUT overrides it
DEFAULT_SPEC_TIMEOUT_S = 60.0
#: after the deadline the interruption is repeated at this period [s], so that a spec which
#: swallows one (a bare `except:` in a loop) is interrupted again
_REPEAT_S = 0.05

T = TypeVar("T")


def spec_timeout() -> float:
    """The deadline for running a spec file and its build() [s] (KAPPA_SPEC_TIMEOUT, or 60)."""
    text = os.environ.get("KAPPA_SPEC_TIMEOUT")
    if text is None:
        return DEFAULT_SPEC_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise SpecError(f"KAPPA_SPEC_TIMEOUT={text!r}: a positive number of seconds")
    return value


def load_spec(name_or_path: str = DEFAULT_SPEC) -> PlantSpec:
    """Build and validate a spec by built-in name or from a file defining `build()`."""
    if name_or_path in BUILTIN_SPECS:
        module = importlib.import_module(f"kappa.codegen.specs.{name_or_path}")
        return module.build().validate()
    path = Path(name_or_path)
    if not path.is_file():
        raise SpecError(f"no spec {name_or_path!r}: not a built-in ({', '.join(BUILTIN_SPECS)}) nor a file")
    where = f"spec file {path}"
    timeout = spec_timeout()
    module_spec = importlib.util.spec_from_file_location(f"kappa_user_spec_{path.stem}", path)
    if module_spec is None or module_spec.loader is None:
        raise SpecError(f"{where}: not a Python file")
    module = importlib.util.module_from_spec(module_spec)
    _run_guarded(lambda: module_spec.loader.exec_module(module), f"{where}: running the file", timeout)
    build = getattr(module, "build", None)
    if not callable(build):
        raise SpecError(f"{where} defines no build() function")
    spec = _run_guarded(build, f"{where}: build()", timeout)
    if not isinstance(spec, PlantSpec):
        raise SpecError(f"{where}: build() returned {type(spec).__name__}, not PlantSpec")
    try:
        return dataclasses.replace(spec, source=str(path)).validate()
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}") from exc
    except Exception as exc:  # fields of the wrong type that validate() did not foresee
        raise SpecError(f"{where}: build() returned a PlantSpec that cannot be checked: {_one_line(exc)}") from exc


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _run_guarded(fn: Callable[[], T], where: str, timeout: float) -> T:
    """fn(), with every exception and SystemExit (not KeyboardInterrupt) as one SpecError line."""
    try:
        with deadline(timeout):
            return fn()
    except SpecTimeout:
        raise SpecError(f"{where} did not finish within {timeout:g} s (KAPPA_SPEC_TIMEOUT)") from None
    except SystemExit as exc:
        raise SpecError(f"{where} called sys.exit({exc.code!r}); a spec must return its PlantSpec") from None
    except Exception as exc:
        raise SpecError(f"{where} raised {_one_line(exc)}") from exc


class SpecTimeout(BaseException):
    """Raised inside a spec that overran its deadline. A BaseException, so that the spec's own
    `except Exception` does not swallow it."""


@contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Raise SpecTimeout in the calling thread once `seconds` have passed, and again every 50 ms.

    In the main thread (the CLI) it is SIGALRM through `signal.setitimer`: the handler runs between
    two bytecodes, so it interrupts pure-Python loops, and `time.sleep` or a blocking read. Where
    signals are not available (another thread, a platform without setitimer, or an interval timer
    already in use, as by pytest-timeout) a watchdog thread sets an asynchronous exception on the
    thread (CPython's PyThreadState_SetAsyncExc), which interrupts pure-Python loops but not a sleep.

    Neither interrupts a long call into C (a huge CasADi simplification, numpy on a giant array):
    the exception arrives only once that call returns. Nor can it stop a spec that catches
    BaseException every time it is raised, or that starts processes or threads of its own.
    """
    use_signal = (threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
                  and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0))
    with (_signal_deadline if use_signal else _thread_deadline)(seconds):
        yield


@contextmanager
def _signal_deadline(seconds: float) -> Iterator[None]:
    def interrupt(signum, frame):
        raise SpecTimeout

    previous = signal.signal(signal.SIGALRM, interrupt)
    if previous is None:  # a handler installed outside Python
        previous = signal.SIG_DFL
    signal.setitimer(signal.ITIMER_REAL, seconds, _REPEAT_S)
    try:
        yield
    finally:
        while True:  # a SIGALRM already pending may still be handled while disarming
            try:
                signal.setitimer(signal.ITIMER_REAL, 0.0)
                signal.signal(signal.SIGALRM, previous)
                break
            except SpecTimeout:
                continue


@contextmanager
def _thread_deadline(seconds: float) -> Iterator[None]:
    target = ctypes.c_ulong(threading.get_ident())
    done = threading.Event()
    lock = threading.Lock()

    def watchdog() -> None:
        wait = seconds
        while not done.wait(wait):
            with lock:
                if not done.is_set():
                    ctypes.pythonapi.PyThreadState_SetAsyncExc(target, ctypes.py_object(SpecTimeout))
            wait = _REPEAT_S

    thread = threading.Thread(target=watchdog, name="kappa-spec-deadline", daemon=True)
    thread.start()
    try:
        yield
    finally:
        while True:
            try:
                with lock:
                    done.set()
                    ctypes.pythonapi.PyThreadState_SetAsyncExc(target, None)  # clear one not yet raised
                break
            except SpecTimeout:
                continue
        thread.join()
