"""Real PlatformIO for the tests (tests/firmware/test_platformio.py, test_flash.py).

PlatformIO downloads its atmelavr platform and toolchain on first use, and this machine has no
internet. Beside the repository (in `../shared/platformio-offline`, or that folder one level
further up for a git worktree) there may be a kit whose `make-core.sh DIR` makes a PlatformIO core
directory needing none: the atmelavr platform 5.2.0, Debian's avr-gcc and avrdude as PlatformIO
tool packages, SCons from PyPI. The tests use it where it exists and skip, saying why, where it
does not; a user with the internet needs nothing of it (PlatformIO fetches the same platform).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from kappa.codegen import paths
from kappa.host.emulator import directory_lock

from support import REPO

KIT = Path("shared") / "platformio-offline" / "make-core.sh"


def offline_kit() -> Path | None:
    """make-core.sh of the offline kit beside the repository (or beside the folder of worktrees)."""
    for folder in (REPO.parent, REPO.parent.parent):
        if (folder / KIT).is_file():
            return folder / KIT
    return None


def pio_core() -> Path:
    """A PlatformIO core directory made with the offline kit (once; locked across test workers),
    or skip the test, saying why."""
    kit = offline_kit()
    if kit is None:
        pytest.skip(f"no PlatformIO offline kit (../{KIT}) beside the repository: PlatformIO would have to"
                    " download its atmelavr platform, and this machine has no internet")
    core = paths.build_dir("pio-core")
    with directory_lock(core, ".make-core.lock"):
        if not (core / "platforms" / "atmelavr" / "platform.json").is_file() or \
                not (core / "packages" / "tool-scons" / "scons.py").is_file():
            proc = subprocess.run(["bash", str(kit), str(core)], capture_output=True, text=True, timeout=300)
            assert proc.returncode == 0, f"{kit} failed:\n{proc.stdout}{proc.stderr}"
    return core


def pio(args: list[str], workspace: Path, timeout_s: float = 300) -> subprocess.CompletedProcess:
    """`pio ARGS` on the repository's platformio.ini with the offline core, its build in
    `workspace` (not the checkout's .pio). One at a time: the runs share the core directory."""
    core = pio_core()
    exe = Path(sys.executable).with_name("pio")
    env = dict(os.environ, PLATFORMIO_CORE_DIR=str(core), PLATFORMIO_WORKSPACE_DIR=str(workspace),
               PLATFORMIO_SETTING_ENABLE_TELEMETRY="no", PLATFORMIO_SETTING_CHECK_PLATFORMIO_INTERVAL="9999")
    with directory_lock(core, ".pio-run.lock"):
        return subprocess.run([str(exe), *args, "-d", str(REPO)], capture_output=True, text=True, env=env,
                              cwd=REPO, timeout=timeout_s)
