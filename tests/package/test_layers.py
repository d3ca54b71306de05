"""The layer contracts of pyproject.toml ([tool.importlinter]) hold, and a wrong import is caught.

kappa.codegen imports nothing from kappa.sim or kappa.host; kappa.sim imports only kappa.codegen.
The check is import-linter's, run as `lint-imports` on the installed packages; the second test
copies the packages, adds one import that breaks the contract, and expects the offending line.
"""

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

from support import REPO

LINT = Path(sys.executable).with_name("lint-imports")


def run_lint(*args: str, cwd: Path, env_path: str | None = None) -> subprocess.CompletedProcess:
    env = None
    if env_path is not None:
        import os

        env = {**os.environ, "PYTHONPATH": env_path}
    return subprocess.run([str(LINT), "--no-cache", *args], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=300)


def test_the_layer_contracts_are_kept():
    run = run_lint(cwd=REPO)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout


def write_config(path: Path) -> None:
    """pyproject's [tool.importlinter] as a file of its own (for the copy)."""
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["importlinter"]
    lines = ["[tool.importlinter]", f"root_packages = {cfg['root_packages']!r}".replace("'", '"'),
             "include_external_packages = false"]
    for contract in cfg["contracts"]:
        lines += ["[[tool.importlinter.contracts]]", f'name = "{contract["name"]}"', f'type = "{contract["type"]}"',
                  f"layers = {contract['layers']!r}".replace("'", '"')]
    path.write_text("\n".join(lines) + "\n")


def test_a_wrong_import_in_a_copy_is_caught_with_its_line(tmp_path):
    root = tmp_path / "kappa"
    for package in ("codegen", "sim", "host"):
        shutil.copytree(REPO / package, root / package, ignore=shutil.ignore_patterns("__pycache__"))
    spec_py = root / "codegen" / "spec.py"
    lines = spec_py.read_text().splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("from kappa."))
    lines.insert(at, "from kappa.sim import metrics  # a deliberate layer violation")
    spec_py.write_text("\n".join(lines) + "\n")
    write_config(tmp_path / "contracts.toml")

    run = run_lint("--config", str(tmp_path / "contracts.toml"), cwd=tmp_path, env_path=str(tmp_path))
    assert run.returncode != 0
    assert "kappa.codegen is not allowed to import kappa.sim" in run.stdout
    assert f"kappa.codegen.spec -> kappa.sim.metrics (l.{at + 1})" in run.stdout
