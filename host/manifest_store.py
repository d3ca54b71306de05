"""The local manifest store: every firmware kappa builds registers its manifest here, by spec hash.

A board says in HELLO which spec its firmware was built for (the 32-bit spec hash), the hash of
its parameter table and of its telemetry layout, and the generator version: together they name
the manifest a host needs to talk to it. `register` copies a build's kappa_manifest.json to

    <kappa.codegen.paths.manifest_store_dir()>/<HASH32>-<PARAM_HASH>-<TELEMETRY_HASH>-<GENERATOR>.json

(~/.cache/kappa/manifests unless $KAPPA_MANIFEST_STORE says otherwise), and `find` picks the one
matching a HELLO. Written by hand: a folder of JSON files keyed by name needs no library.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from kappa.codegen import manifest as manifest_module
from kappa.codegen import paths

__all__ = ["register", "find", "store_dir", "entry_name", "missing_hint"]


def store_dir() -> Path:
    return paths.manifest_store_dir()


def _param_hash(manifest: dict) -> int:
    from kappa.host.board import expected_param_hash   # host.board imports nothing from here

    return expected_param_hash(manifest)


def entry_name(spec_hash32: int, param_hash: int, telemetry_hash: int, generator_version: int) -> str:
    return f"{spec_hash32:08X}-{param_hash:04X}-{telemetry_hash:04X}-{generator_version:04X}.json"


def _name_of(manifest: dict) -> str:
    return entry_name(manifest["spec"]["hash32"], _param_hash(manifest),
                      manifest_module.telemetry_hash(manifest["telemetry"]),
                      manifest_module.version_code(manifest["generator"]["version"]))


def register(manifest_path: Path | str) -> Path:
    """Copy a build's manifest into the store (atomically; the same name again replaces it)."""
    text = Path(manifest_path).read_text()
    manifest = manifest_module.load(manifest_path)
    folder = store_dir()
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / _name_of(manifest)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".register-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def find(hello) -> dict | None:
    """The stored manifest of the firmware that sent `hello` (a host.board.Hello), or None."""
    path = store_dir() / entry_name(hello.spec_hash, hello.param_hash, hello.telemetry_hash,
                                    hello.generator_version)
    try:
        return manifest_module.load(path)
    except (OSError, ValueError, json.JSONDecodeError):
        return None


def missing_hint(hello) -> str:
    """What to do about a board whose manifest is not in the store."""
    return (f"the board runs spec {hello.spec_name!r} (hash 0x{hello.spec_hash:08X}) and no manifest for it is in"
            f" {store_dir()}: build its firmware here (kappa build --spec {hello.spec_name}, which registers the"
            " manifest), or give --manifest PATH to the kappa_manifest.json of the build that was flashed")
