"""Outputs that appear whole or not at all: every command writes its files through here.

A command stages each output it will write (`Outputs.file`, `Outputs.directory`) before it does
the work: the destination is checked at once (a path inside a regular file, an unwritable
folder, a folder where a file should go) and refused in one line naming the argument, so a
long run never starts only to fail at its end. The writer then writes into a temporary name in
the destination's own folder (`.NAME.kappa-tmp-XXXX`); `commit()` renames every staged output
into place (`os.replace`: atomic per file on POSIX), and an error or Ctrl-C before it removes
the temporary files and any folder the staging created. So `kappa sim fig12 --plot DIR --csv
afile/x.csv` refuses `--csv` before running and leaves no PNG behind, and a reader never sees
half a file.

    with Outputs() as out:
        png_dir = out.directory(args.plot, "--plot")     # a temporary folder beside DIR
        csv = out.file(args.csv, "--csv")                # a temporary file beside x.csv
        ... write into png_dir and csv ...
    # here everything is in place, or nothing is

Written by hand: the standard library has the pieces (tempfile, os.replace) but no transaction
over several files, and no check of a destination that names the command-line argument.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from kappa.codegen.errors import KappaError

__all__ = ["OutputError", "Outputs", "check_destination", "write_text", "TMP_MARK"]

TMP_MARK = ".kappa-tmp-"


class OutputError(KappaError, ValueError):
    """A destination that cannot be written, named by its command-line argument (exit status 2)."""


def _label(argument: str | None, path: Path) -> str:
    return f"{argument} {path}" if argument else str(path)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _first_existing(path: Path) -> Path:
    """The nearest ancestor of `path` (or `path` itself) that exists."""
    probe = path
    while not probe.exists() and probe != probe.parent:
        if probe.is_symlink():          # a dangling link: what would be written through it
            break
        probe = probe.parent
    return probe


def check_destination(path: Path | str, argument: str | None = None, kind: str = "file") -> Path:
    """Refuse, in one line naming `argument`, a destination that cannot become a `kind`
    ("file" or "dir"): an existing path of the other kind, an ancestor that is a regular file,
    a folder this user cannot write, a special file. Returns the path."""
    path = Path(path)
    where = _label(argument, path)
    if str(path) == "":
        raise OutputError(f"{argument or 'output'}: an empty path")
    if path.exists() or path.is_symlink():
        if kind == "file" and path.is_dir():
            raise OutputError(f"{where}: is a folder; give a file name")
        if kind == "file" and path.exists() and not path.is_file():
            raise OutputError(f"{where}: not a regular file (a device or a pipe)")
        if kind == "dir" and not path.is_dir():
            raise OutputError(f"{where}: exists and is not a folder")
        folder = path.parent if kind == "file" else path
    else:
        folder = _first_existing(path.parent)
        if not folder.is_dir():
            raise OutputError(f"{where}: {folder} is a file, not a folder")
    _probe(folder, where)
    if kind == "file" and path.is_file():
        try:
            with open(path, "r+b"):
                pass
        except OSError as exc:
            raise OutputError(f"{where}: cannot be rewritten: {_reason(exc)}") from None
    return path


def _probe(folder: Path, where: str) -> None:
    """Can a file be created in `folder`? Asked of the file system itself (os.access says yes to
    root everywhere, also in /proc)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{where}: cannot write into {folder} (permission denied)")
    try:
        fd, name = tempfile.mkstemp(prefix=f".kappa-probe{TMP_MARK}", dir=folder)
    except OSError as exc:
        raise OutputError(f"{where}: cannot write into {folder}: {_reason(exc)}") from None
    os.close(fd)
    os.unlink(name)


@dataclass
class _Staged:
    final: Path
    temp: Path
    kind: str                 # "file" or "dir"
    argument: str | None


class Outputs:
    """A transaction over the output files and folders of one command (see the module doc)."""

    def __init__(self) -> None:
        self._staged: list[_Staged] = []
        self._created: list[Path] = []     # folders made for the staging, deepest last
        self.committed = False

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.rollback()

    def _make_parents(self, folder: Path, argument: str | None, final: Path) -> None:
        missing = []
        probe = folder
        while not probe.exists():
            missing.append(probe)
            probe = probe.parent
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                raise OutputError(f"{_label(argument, final)}: cannot create {d}: {_reason(exc)}") from None
            self._created.append(d)

    def file(self, path: Path | str, argument: str | None = None) -> Path:
        """A temporary file beside `path` to write instead of it; renamed to `path` at commit."""
        final = check_destination(path, argument, "file")
        self._make_parents(final.parent, argument, final)
        try:
            fd, name = tempfile.mkstemp(prefix=f".{final.name}{TMP_MARK}", dir=final.parent)
        except OSError as exc:
            raise OutputError(f"{_label(argument, final)}: cannot write: {_reason(exc)}") from None
        os.close(fd)
        temp = Path(name)
        os.chmod(temp, 0o666 & ~_umask())      # mkstemp's 0600 would outlive the rename
        self._staged.append(_Staged(final, temp, "file", argument))
        return temp

    def directory(self, path: Path | str, argument: str | None = None) -> Path:
        """A temporary folder beside `path` to fill instead of it; at commit its files move into
        `path` (created if missing; files already there and not rewritten stay)."""
        final = check_destination(path, argument, "dir")
        self._make_parents(final.parent, argument, final)
        try:
            temp = Path(tempfile.mkdtemp(prefix=f".{final.name}{TMP_MARK}", dir=final.parent))
        except OSError as exc:
            raise OutputError(f"{_label(argument, final)}: cannot write: {_reason(exc)}") from None
        os.chmod(temp, 0o777 & ~_umask())
        self._staged.append(_Staged(final, temp, "dir", argument))
        return temp

    def final_path(self, temp_path: Path | str) -> Path:
        """Where a path inside a staged temporary file or folder ends up after the commit."""
        temp_path = Path(temp_path)
        for s in self._staged:
            if temp_path == s.temp:
                return s.final
            if s.kind == "dir" and temp_path.is_relative_to(s.temp):
                return s.final / temp_path.relative_to(s.temp)
        return temp_path

    def commit(self) -> None:
        """Move every staged output into place; then nothing temporary is left."""
        if self.committed:
            return
        try:
            for s in self._staged:
                if s.kind == "file":
                    os.replace(s.temp, s.final)
                elif not s.final.exists():
                    os.replace(s.temp, s.final)
                else:
                    _merge_into(s.temp, s.final)
        except OSError as exc:
            self.rollback()
            raise OutputError(f"{_label(s.argument, s.final)}: cannot move the output into place:"
                              f" {_reason(exc)}") from None
        self.committed = True
        self._staged.clear()
        self._created.clear()

    def rollback(self) -> None:
        """Remove the temporary outputs and the folders the staging created (if left empty)."""
        for s in self._staged:
            if s.kind == "dir":
                shutil.rmtree(s.temp, ignore_errors=True)
            else:
                s.temp.unlink(missing_ok=True)
        self._staged.clear()
        for d in reversed(self._created):
            try:
                d.rmdir()
            except OSError:
                pass
        self._created.clear()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _merge_into(source: Path, target: Path) -> None:
    """Move the files of the folder `source` into the existing folder `target`, then remove it."""
    for item in sorted(source.rglob("*")):
        dest = target / item.relative_to(source)
        if item.is_dir():
            dest.mkdir(exist_ok=True)
        else:
            os.replace(item, dest)
    shutil.rmtree(source, ignore_errors=True)


def write_text(path: Path | str, text: str, argument: str | None = None) -> Path:
    """Write one text file whole: through a temporary name, renamed when complete."""
    with Outputs() as out:
        out.file(path, argument).write_text(text)
    return Path(path)
