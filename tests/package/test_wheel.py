"""A wheel built from the repository works on its own: installed (not editable) into a fresh
virtual environment and run from another directory, with nothing of the checkout on its path."""

import json
import subprocess
import sys
import venv
import zipfile

import pytest

from support import REPO

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(bin dir, work dir) of a fresh venv with the wheel installed (dependencies from PyPI or pip's cache)."""
    tmp = tmp_path_factory.mktemp("wheel")
    wheels = tmp / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels), str(REPO)], check=True, capture_output=True, timeout=600)
    (wheel,) = wheels.glob("kappa-*.whl")
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    pip = subprocess.run([str(env_dir / "bin" / "python"), "-m", "pip", "install", "-q",
                          "--disable-pip-version-check", str(wheel)], capture_output=True, text=True, timeout=1200)
    assert pip.returncode == 0, pip.stderr[-2000:]
    work = tmp / "elsewhere"
    work.mkdir()
    return env_dir / "bin", work, wheel


def kappa(installed, *args):
    bin_dir, work, _ = installed
    return subprocess.run([str(bin_dir / "kappa"), *args], cwd=work, capture_output=True, text=True, timeout=600,
                          env={"PATH": f"{bin_dir}:/usr/bin:/bin", "HOME": str(work)})


def test_the_wheel_carries_templates_specs_and_firmware(installed):
    names = set(zipfile.ZipFile(installed[2]).namelist())
    for needed in ("kappa/codegen/templates/kappa_controller.c.j2", "kappa/codegen/specs/lever_arm.py",
                   "kappa/firmware/src/app.c", "kappa/firmware/Makefile", "kappa/firmware/emulator/harness.c",
                   "kappa/firmware/generated/kappa_manifest.json", "kappa/host/cli.py",
                   "kappa/sim/experiments/paper/fig4.toml", "kappa/sim/experiments/paper/fig13.toml"):
        assert needed in names
    assert not any(n.startswith(("codegen/", "sim/", "host/", "tests/")) for n in names)  # nothing at the top level
    assert not any(n.endswith((".o", ".elf", ".so")) for n in names)


def test_version_generate_and_sim_run_from_another_directory(installed):
    bin_dir, work, _ = installed
    version = kappa(installed, "--version")
    assert version.returncode == 0 and version.stdout.startswith("kappa "), version.stderr

    out = work / "gen"
    gen = kappa(installed, "generate", "--out", str(out))
    assert gen.returncode == 0, gen.stderr
    assert (out / "kappa_controller.c").read_text() == (REPO / "firmware/generated/kappa_controller.c").read_text()

    sim = kappa(installed, "sim", "fig4", "--json")
    assert sim.returncode == 0, sim.stderr
    result = json.loads(sim.stdout)
    assert result["scenario"] == "fig4" and len(result["runs"]) == 2
    import_path = subprocess.run([str(bin_dir / "python"), "-c", "import kappa.codegen; print(kappa.codegen.__file__)"],
                                 cwd=work, capture_output=True, text=True).stdout
    assert "site-packages" in import_path and str(REPO) not in import_path
