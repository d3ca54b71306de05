"""The on-disk cache of fixed-point builds: the design and the emitted step, reused by a second
`kappa generate`, `kappa sil` or `kappa pil --numeric fixed` with the same inputs.

The design search and the AVR step's variant search take seconds; what they produce depends
only on their inputs, so an entry is keyed (as acados keys its builds) by a SHA-256 of

- the spec's hash (its canonical form: model, ranges, tunables with their bounds),
- the controller options and the fixed-point options (the reprs of the validated dataclasses),
- every tunable's bounds and default (in the spec hash already; stated so the key says it),
- the generator's name and version and a SHA-256 of its own sources (codegen/**/*.py and the
  templates), so any change to the generator is another key,
- the Python, numpy and casadi versions (an entry is a pickle of numpy arrays).

Entries live in `default_root()` (build/fixed_design) as ``<spec>-<key[:24]>.pkl``: one header
line, ``FORMAT <key> <sha256 of the payload>``, then the payload: a pickle, zlib-compressed
(12 MB of interval arrays for the lever arm become 1.4 MB, for 50 ms). A reader checks the
format, the whole key and the digest, and treats a mismatch, a short file or anything the
unpickling raises as a miss: the entry is rebuilt and replaced. A writer holds an exclusive
lock (fcntl.flock on ``<entry>.lock``) around "look again, build, write", so concurrent
processes (pytest-xdist workers, a `sil` beside a `generate`) build once while the others wait
and then read; the entry is written under a temporary name in the same folder and renamed
(os.replace), so no reader ever sees half of one. The folder keeps the `KEEP` newest entries.

Pickle runs code when it is read: an entry is trusted exactly as far as the build folder that
holds it, which already holds the SIL libraries and firmware kappa loads and runs.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
import platform
import re
import tempfile
import time
import zlib
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import fields
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterator

from kappa.codegen import paths

FORMAT = b"kappa-fixed-build-2"
#: entries kept in the folder (the oldest beyond this are removed after a write)
KEEP = 32


_ROOT: ContextVar[Path | None] = ContextVar("kappa_fixed_cache_root", default=None)


def default_root() -> Path:
    """build/fixed_design (under paths.build_root()), or the folder `using_root` set."""
    return _ROOT.get() or paths.build_dir("fixed_design")


@contextmanager
def using_root(root: Path | str) -> Iterator[None]:
    """Keep the entries of the builds inside the block in root (the bench's cold measurement)."""
    token = _ROOT.set(Path(root))
    try:
        yield
    finally:
        _ROOT.reset(token)


@lru_cache(maxsize=None)
def generator_sources_hash() -> str:
    """SHA-256 of the generator's own sources: every .py and .j2 under codegen/."""
    h = hashlib.sha256()
    for path in sorted(paths.CODEGEN_DIR.rglob("*")):
        if path.suffix in (".py", ".j2") and "__pycache__" not in path.parts:
            h.update(path.relative_to(paths.CODEGEN_DIR).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def key_of(spec, options, fixed) -> str:
    """The cache key of a fixed build (see the module docstring); options validated, fixed the
    FixedOptions used (not None)."""
    import casadi
    import numpy

    from kappa.codegen import backends as gen

    tunables = [(t.name, repr(t.min), repr(t.max), repr(t.default), t.kind) for t in spec.tunables]
    parts = [
        FORMAT.decode(), spec.hash, repr(options), repr(fixed), repr(tunables),
        gen.GENERATOR_NAME, gen.GENERATOR_VERSION, generator_sources_hash(),
        platform.python_version(), numpy.__version__, casadi.__version__,
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def entry_path(spec_name: str, key: str, root: Path | None = None) -> Path:
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", spec_name)[:40] or "spec"
    return (root or default_root()) / f"{safe}-{key[:24]}.pkl"


def read(path: Path, key: str):
    """The payload stored at path for key, or None (missing, foreign, truncated or corrupt)."""
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    head, sep, payload = blob.partition(b"\n")
    if not sep:
        return None
    parts = head.split(b" ")
    if len(parts) != 3 or parts[0] != FORMAT or parts[1] != key.encode():
        return None
    if hashlib.sha256(payload).hexdigest().encode() != parts[2]:
        return None
    try:
        return pickle.loads(zlib.decompress(payload))
    except Exception:  # a foreign or damaged pickle is a miss, whatever it raises
        return None


def write(path: Path, key: str, payload) -> None:
    """Store payload atomically (temporary file in the same folder, then os.replace)."""
    data = zlib.compress(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL), 1)
    blob = b" ".join([FORMAT, key.encode(), hashlib.sha256(data).hexdigest().encode()]) + b"\n" + data
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _prune(path.parent)


def _prune(root: Path) -> None:
    """Keep the KEEP newest entries, and drop temporary files a killed writer left (an hour
    old). Lock files stay: removing one another process holds would let a third one in."""
    def age(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0

    for old in sorted(root.glob("*.pkl"), key=age, reverse=True)[KEEP:]:
        old.unlink(missing_ok=True)
    now = time.time()
    for tmp in root.glob("*.tmp"):
        if now - age(tmp) > 3600.0:
            tmp.unlink(missing_ok=True)


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(str(path) + ".lock", "a+b") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


def load_or_build(path: Path, key: str, build: Callable[[], object], valid: Callable[[object], bool]):
    """(payload, hit): the stored payload for key if there is a valid one, else build() stored.

    valid(payload) checks a payload's shape (a foreign entry that happens to unpickle is then
    a miss too). Only one process builds a given entry at a time."""
    payload = read(path, key)
    if payload is not None and valid(payload):
        return payload, True
    with _locked(path):
        payload = read(path, key)  # another process may have built it while we waited
        if payload is not None and valid(payload):
            return payload, True
        payload = build()
        try:
            write(path, key, payload)
        except OSError:
            pass  # a read-only or full build folder: the build is still good, only not kept
        return payload, False


# --------------------------------------------------------------------------- FixedBuild
def design_state(design) -> dict:
    """The computed parts of a FixedDesign (its cached properties, e.g. `chosen`): what a
    fresh FixedDesign of the same inputs needs to answer every question without redoing them."""
    from functools import cached_property

    names = {n for klass in type(design).__mro__ for n, v in vars(klass).items() if isinstance(v, cached_property)}
    return {n: v for n, v in vars(design).items() if n in names}


def restore_design(spec, options, fixed, state: dict):
    """A FixedDesign of these inputs with the stored computed parts in place."""
    from kappa.codegen.fixed.design import FixedDesign

    design = FixedDesign(spec, options, fixed)
    vars(design).update(state)
    return design


def _valid_build_payload(payload) -> bool:
    from kappa.codegen.fixed.backend import FixedBuild

    if not isinstance(payload, dict) or set(payload) != {"build", "design"}:
        return False
    b = payload["build"]
    return (isinstance(b, dict) and set(b) == {f.name for f in fields(FixedBuild)} - {"design", "cached_from"}
            and isinstance(b["files"], dict) and all(isinstance(v, str) for v in b["files"].values())
            and isinstance(b["report"], dict) and isinstance(b["context"], dict)
            and isinstance(payload["design"], dict) and "chosen" in payload["design"])


def cached_fixed_build(spec, options, fixed, render: Callable, root: Path | None = None):
    """(FixedBuild, hit): render(spec, options, fixed) through the disk cache."""
    from kappa.codegen.fixed.backend import FixedBuild

    key = key_of(spec, options, fixed)
    path = entry_path(spec.name, key, root)
    built: dict = {}

    def build() -> dict:
        b = render(spec, options, fixed)
        built["build"] = b
        return {"build": {"files": b.files, "report": b.report, "context": b.context},
                "design": design_state(b.design)}

    payload, hit = load_or_build(path, key, build, _valid_build_payload)
    if not hit:
        return built["build"], False
    design = restore_design(spec, options, fixed, payload["design"])
    return FixedBuild(design=design, cached_from=path, **payload["build"]), True
