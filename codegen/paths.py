"""Where kappa's own files are and where it builds: the one module that knows the layout.

kappa runs from a source checkout (``pip install -e .``, the folders codegen/, sim/, host/ and
firmware/ side by side under the repository root) or from an installed wheel, where the same
folders sit under ``site-packages/kappa/``. Both look the same from here: `PACKAGE_ROOT` is the
folder that holds codegen/ and firmware/.

Build outputs (firmware ELFs, SIL libraries, the fixed-point design cache) go to
``<repository>/build`` in a checkout, and to the user's cache directory otherwise, because an
installed package's folder may not be writable. ``KAPPA_BUILD_DIR`` overrides both.

The manifest store (host.manifest_store: every firmware kappa builds leaves its manifest there, so
a board command finds it from the spec hash the board says in HELLO) is
``$XDG_CACHE_HOME/kappa/manifests`` (``~/.cache/kappa/manifests``) for checkouts and installed
copies alike, so a board built from one checkout is understood from another;
``KAPPA_MANIFEST_STORE`` overrides it.
"""

from __future__ import annotations

import os
from pathlib import Path

#: the folder holding codegen/, sim/, host/ and firmware/ (the repository root in a checkout)
PACKAGE_ROOT = Path(__file__).resolve().parent.parent
CODEGEN_DIR = PACKAGE_ROOT / "codegen"
TEMPLATES_DIR = CODEGEN_DIR / "templates"
FIRMWARE_DIR = PACKAGE_ROOT / "firmware"
#: the committed generated sources of the default spec (what PlatformIO builds)
GENERATED_DIR = FIRMWARE_DIR / "generated"


def is_checkout() -> bool:
    """True when running from a source checkout (the repository's pyproject.toml is beside us)."""
    return (PACKAGE_ROOT / "pyproject.toml").is_file()


def _user_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "kappa"


def build_root() -> Path:
    """The root of every build output: $KAPPA_BUILD_DIR, else <repo>/build, else ~/.cache/kappa/build."""
    override = os.environ.get("KAPPA_BUILD_DIR")
    if override:
        return Path(override).expanduser().resolve()
    if is_checkout():
        return PACKAGE_ROOT / "build"
    return _user_cache_dir() / "build"


def manifest_store_dir() -> Path:
    """The manifest store: $KAPPA_MANIFEST_STORE, else ~/.cache/kappa/manifests (not created here)."""
    override = os.environ.get("KAPPA_MANIFEST_STORE")
    if override:
        return Path(override).expanduser().resolve()
    return _user_cache_dir() / "manifests"


def build_dir(*parts: str) -> Path:
    """A folder under `build_root()` (not created here)."""
    return build_root().joinpath(*parts)


def default_generate_dir() -> Path:
    """Where `kappa generate` writes without --out: firmware/generated in a checkout (the
    committed sources), ./kappa-generated in the working directory for an installed copy."""
    return GENERATED_DIR if is_checkout() else Path.cwd() / "kappa-generated"
