"""Generated C compiled into a host shared library, cached by content: what SIL loads.

`shared_library` writes the files into a fresh directory under `root`, compiles the named
sources with

    gcc -std=c99 -O2 -shared -fPIC -ffp-contract=off -Wall -Wextra -Werror -pedantic

into <root>/<prefix>-<content hash>/<lib_name> and returns that path. The hash covers the files,
the command and the compiler's version line, so an unchanged controller is never rebuilt; the
directory is renamed into place, atomically, so parallel test workers may share it.
`-ffp-contract=off` keeps every float operation rounded on its own, as on the AVR (no fused
multiply-add), which is what the float back end's equivalence bound assumes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

from kappa.codegen import generate as gen
from kappa.codegen.errors import KappaError

CC = os.environ.get("KAPPA_HOST_CC", "gcc")
CFLAGS = ("-std=c99", "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
          "-pedantic", "-Wl,-Bsymbolic")


class HostBuildError(KappaError):
    """Generated C did not compile for the host (or no host compiler)."""


@lru_cache(maxsize=None)
def compiler_id() -> str:
    try:
        return subprocess.run([CC, "--version"], capture_output=True, text=True, check=True).stdout.splitlines()[0]
    except (OSError, subprocess.CalledProcessError) as exc:
        raise HostBuildError(f"host C compiler {CC!r} not usable: {exc}") from exc


def shared_library(files: dict[str, str], sources: list[str], root: Path, prefix: str, lib_name: str) -> Path:
    """Compile (unless cached) `sources`, names among `files`, into a shared library; its path."""
    command = [CC, *CFLAGS]
    key = gen.content_hash(files, [" ".join(command), *sources, compiler_id()])[:16]
    target = root / f"{prefix}-{key}"
    lib = target / lib_name
    if lib.exists():
        return lib
    root.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{prefix}-", dir=root))
    for name, text in files.items():
        (work / name).write_text(text)
    cmd = command + ["-I", str(work), *[str(work / s) for s in sources], "-lm", "-o", str(work / lib_name)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        shutil.rmtree(work, ignore_errors=True)
        raise HostBuildError(f"{' '.join(cmd)} failed:\n{proc.stderr[-4000:]}")
    try:
        work.rename(target)  # atomic; another process may have won the race
    except OSError:
        shutil.rmtree(work, ignore_errors=True)
        if not lib.exists():
            raise
    return lib
