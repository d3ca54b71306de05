"""Shared fixtures, and the suite's one skip guard.

Markers (pyproject.toml): `avr` for tests that need the AVR toolchain and simavr (skipped, with
the missing tools named, where they are absent), `slow` for scenario-length runs. `make test`
runs everything; `make test-fast` runs neither.

`xdist_group("realtime")` (with `make test`'s `--dist loadgroup`) puts the tests whose emulated
board runs in real time against the host (the flood, the failsafe timing, the retries) and the
browser tests (chromium is the heaviest load the suite makes) on one worker, one after another:
run beside chromium, the real-time ones lost their timing (a flood's frame accounting, a heartbeat
within two periods).
"""

import os
import tempfile

import pytest

from kappa.codegen.controller import Controller
from kappa.codegen.specs import load_spec


# every firmware build registers its manifest (host.manifest_store): the suite's go to a store of
# its own, not the user's ~/.cache/kappa/manifests (subprocesses inherit it)
os.environ.setdefault("KAPPA_MANIFEST_STORE", tempfile.mkdtemp(prefix="kappa-test-manifests-"))


def pytest_collection_modifyitems(config, items):
    """Skip every `avr` test, saying which tools are missing, where the toolchain is absent."""
    from kappa.host.emulator import missing_tools

    missing = missing_tools()
    if not missing:
        return
    skip = pytest.mark.skip(reason=f"AVR toolchain/simavr absent: {', '.join(missing)}"
                                   " (apt-get install -y gcc-avr avr-libc binutils-avr simavr libsimavr-dev)")
    for item in items:
        if "avr" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def spec():
    return load_spec()


@pytest.fixture(scope="session")
def controller(spec):
    return Controller(spec)
