"""The batch's mapped Functions compiled to machine code with the system C compiler, cached on disk.

Why: CasADi's virtual machine spends about 2.5 us per sample on the lever arm's RK4 period and
0.45 us on the controller step; the same Functions emitted by CasADi's own CodeGenerator and
built with `cc -O2` (no -ffast-math, so IEEE operations in the same order, and the same libm)
take about 0.5 us and 0.05 us, and give the same bits (the batch tests compare every sample with
the scalar run either way). The source is named by its SHA-256, so a Function is compiled once
per machine and shared by every worker process (written to a temporary name, then renamed).
Without a compiler (or with KAPPA_TUNE_COMPILE=0) the batch uses the virtual machine, with the
reason in `why_not`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from kappa.codegen.paths import build_dir

_LOADED: dict[str, ca.Function] = {}
why_not: str | None = None


def compiler() -> str | None:
    """The C compiler: $CC, else cc or gcc on PATH; None when disabled or absent (see why_not)."""
    global why_not
    if os.environ.get("KAPPA_TUNE_COMPILE", "1") == "0":
        why_not = "KAPPA_TUNE_COMPILE=0"
        return None
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    why_not = "no C compiler (cc, gcc or $CC) on PATH"
    return None


def compiled(function: ca.Function) -> ca.Function:
    """`function` as machine code, or itself when there is no compiler or the build fails."""
    global why_not
    cc = compiler()
    if cc is None:
        return function
    name = function.name()
    with tempfile.TemporaryDirectory() as tmp:
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        generator.generate(tmp + os.sep)
        source = (Path(tmp) / f"{name}.c").read_text()
    digest = hashlib.sha256(source.encode()).hexdigest()[:20]
    if digest in _LOADED:
        return _LOADED[digest]
    folder = build_dir("tune")
    library = folder / f"{name}-{digest}.so"
    if not library.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        src = folder / f".{name}-{digest}.{os.getpid()}.c"  # per process: workers may compile at once
        src.write_text(source)
        part = folder / f".{library.name}.{os.getpid()}.part"
        try:
            done = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-o", str(part), str(src), "-lm"],
                                  capture_output=True, text=True, timeout=300)
        finally:
            src.unlink(missing_ok=True)
        if done.returncode != 0:
            part.unlink(missing_ok=True)
            why_not = f"{cc} failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}"
            return function
        part.replace(library)
    loaded = ca.external(name, str(library))
    _LOADED[digest] = loaded
    return loaded
