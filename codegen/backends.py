"""The C back ends behind one interface, registered in one table: what `--numeric` chooses.

    backend = backends.get("fixed")
    rendering = backend.render(spec, options)          # files + report, nothing written
    written = backends.generate(spec, options, out, "fixed")

A `Backend` renders a spec and its controller options to files and reports what it did
(`Rendering`); it also says which files the host's SIL library is compiled from (`HostLibrary`)
and which files the firmware build reads from its generated directory. Everything that
generates C for a numeric (`kappa generate` and its `--check`, SIL, PIL, the firmware build,
the benches) asks this table, so adding a back end is one entry here and nothing elsewhere.

The float32 back end is `codegen.generate.FloatBackend`, the fixed-point one
`codegen.fixed.backend.FixedBackend`; both are imported only when asked for (the fixed one
pulls in the whole fixed-point design). File writing, the up-to-date check and the content hash
are here because they are the same for every back end.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, ContextManager, Iterable, Mapping, Protocol, runtime_checkable

from kappa.codegen import paths
from kappa.codegen.errors import KappaError

GENERATOR_NAME = "kappa-codegen"
# 0.2: the ESO's third state is eta / b [N m]; 0.3: innovation limit; 0.4: fixed point rounds the
# torque bounds inward and has kappa_input_to_q / kappa_output_from_q; 0.5: the float step's sums
# and differences go through kappa_add / kappa_sub (exact_sums.c.j2)
GENERATOR_VERSION = "0.5.0"


@dataclass(frozen=True)
class Rendering:
    """What a back end made of one spec and option set; nothing is written yet.

    files : its own files (name -> text): written by `generate`, compared by `differences`.
    report : JSON-able account of what it did (the fixed-point back end: every proven bound).
    summary : a few lines for the terminal (may be empty).
    brief : the parts of `report` that `kappa generate --json` prints (the fixed point's bounds
        and verdict).
    shared : files it needs beside its own that another back end owns (the fixed point's
        kappa_config.h is the float back end's): written only where missing, never compared.
    notes : lines for stderr about how it was made (the fixed point's design read from the cache).
    """

    numeric: str
    files: Mapping[str, str]
    report: Mapping = field(default_factory=dict)
    summary: tuple[str, ...] = ()
    shared: Mapping[str, str] = field(default_factory=dict)
    brief: Mapping = field(default_factory=dict)
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class HostLibrary:
    """What the host's SIL shared library is compiled from (codegen.host_library.shared_library).

    The library exports the float API both back ends share (kappa_params_init, kappa_param_set,
    kappa_state_init, kappa_step, kappa_reduction_factor) and `kappa_sil_sizes(which)`, the
    bytes of kappa_params_t, kappa_derived_t, kappa_state_t and kappa_output_t (which = 0..3),
    plus whatever the back end's host shim adds.
    """

    files: Mapping[str, str]
    sources: tuple[str, ...]  # the .c files among `files` that are compiled
    lib_name: str  # e.g. libkappa_sil.so
    build_subdir: str  # under the build root, e.g. "sil"
    prefix: str  # directory name prefix (the spec's name)


@runtime_checkable
class Backend(Protocol):
    """One C back end (see the module docstring)."""

    #: the name `--numeric` takes ("float", "fixed"), also the firmware's `make NUMERIC=`
    numeric: str
    #: one line for --help
    description: str
    #: what a SIL or PIL run with it adds to its title ("software in the loop, fixed point"; "": nothing)
    run_label: str
    #: what its generated code is called in labels ("C", "fixed-point C")
    code_label: str
    #: names of the files the firmware build reads from its generated directory
    firmware_file_names: tuple[str, ...]

    def render(self, spec, options) -> Rendering:
        """Generate every file of this back end for `spec` and `options` (ControllerOptions)."""
        ...

    def host_library(self, spec, options) -> HostLibrary:
        """The sources of the host (SIL) library for `spec` and `options`."""
        ...

    def firmware_files(self, spec, options) -> dict[str, str]:
        """Every file of `firmware_file_names`, rendered."""
        ...

    def summary(self, spec, options) -> tuple[str, ...]:
        """Lines a command prints after using this back end for `spec` and `options` (the fixed
        point: its proven bound, ending with the verdict line; the float one: none)."""
        ...

    def progress(self) -> ContextManager:
        """A context that shows the progress of this back end's slow work done inside it (the
        fixed point: a bar on a terminal for a design that runs over a second)."""
        ...


def _float() -> Backend:
    from kappa.codegen.generate import FloatBackend

    return FloatBackend()


def _fixed() -> Backend:
    from kappa.codegen.fixed.backend import FixedBackend

    return FixedBackend()


#: numeric -> how to make its back end (imported on first use)
BACKENDS: dict[str, Callable[[], Backend]] = {"float": _float, "fixed": _fixed}
NUMERICS: tuple[str, ...] = tuple(BACKENDS)
DEFAULT_NUMERIC = "float"
_MADE: dict[str, Backend] = {}


def get(numeric: str | Backend = DEFAULT_NUMERIC) -> Backend:
    """The back end for `numeric` (a Backend passes through, so callers may hand in one with
    non-default options, e.g. FixedBackend(FixedOptions(...)))."""
    if not isinstance(numeric, str):
        return numeric
    if numeric not in BACKENDS:
        raise KappaError(f"numeric back end {numeric!r} is not available; choose from {', '.join(NUMERICS)}")
    if numeric not in _MADE:
        _MADE[numeric] = BACKENDS[numeric]()
    return _MADE[numeric]


# --------------------------------------------------------------------------- files
@dataclass(frozen=True)
class Generated:
    """What `generate` wrote: the rendering and the path of every file it holds."""

    rendering: Rendering
    out: Path
    paths: dict[str, Path]


def render(spec, options=None, numeric: str | Backend = DEFAULT_NUMERIC) -> Rendering:
    """`get(numeric).render(spec, options)` with the options validated."""
    from kappa.codegen.controller import ControllerOptions

    return get(numeric).render(spec, (options or ControllerOptions()).validate())


def generate(spec, options=None, out_dir: Path | str | None = None,
             numeric: str | Backend = DEFAULT_NUMERIC) -> Generated:
    """Render (every error before anything is written), then write into `out_dir` (default
    firmware/generated/): the back end's files, and its shared files where missing."""
    rendering = render(spec, options, numeric)
    out = Path(out_dir) if out_dir is not None else paths.default_generate_dir()
    shared = {n: t for n, t in rendering.shared.items() if not (out / n).exists()}
    written = write_files({**rendering.files, **shared}, out)
    return Generated(rendering, out, written)


def differences(rendering: Rendering, out_dir: Path | str) -> list[str]:
    """Names of the rendering's own files that are missing from or differ in `out_dir`."""
    out = Path(out_dir)
    return [name for name, text in rendering.files.items()
            if not (out / name).exists() or (out / name).read_text() != text]


def write_files(files: Mapping[str, str], out: Path) -> dict[str, Path]:
    """Write name -> text into `out`, each atomically, leaving unchanged files untouched."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    for name, text in files.items():
        path = out / name
        if not path.exists() or path.read_text() != text:
            tmp = path.with_suffix(path.suffix + ".tmp")
            tmp.write_text(text)
            tmp.replace(path)
        written[name] = path
    return written


def content_hash(files: Mapping[str, str], extra: Iterable[str] = ()) -> str:
    """SHA-256 over file names and contents (and `extra` strings): a build-cache key."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + files[name].encode() + b"\0")
    for item in extra:
        h.update(item.encode() + b"\0")
    return h.hexdigest()
