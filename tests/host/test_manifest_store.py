"""The local manifest store (host/manifest_store.py): builds register their manifest by spec hash,
board commands find it from HELLO, an unknown hash says how to get it; and the whole path with a
spec of one's own: `kappa serve --spec ... --plant`, then param list, telemetry capture and
telemetry plot with only --port."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from kappa.codegen import manifest as manifest_module
from kappa.codegen import paths
from kappa.host import manifest_store
from kappa.host.board import expected_param_hash
from support import REPO, SPECS

DEFAULT_MANIFEST = paths.GENERATED_DIR / "kappa_manifest.json"


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("KAPPA_MANIFEST_STORE", str(tmp_path / "store"))
    return tmp_path / "store"


def hello_of(manifest: dict, **changes) -> SimpleNamespace:
    """The HELLO fields a board built from `manifest` sends (those the store keys on)."""
    h = SimpleNamespace(spec_name=manifest["spec"]["name"], spec_hash=manifest["spec"]["hash32"],
                        param_hash=expected_param_hash(manifest),
                        telemetry_hash=manifest_module.telemetry_hash(manifest["telemetry"]),
                        generator_version=manifest_module.version_code(manifest["generator"]["version"]))
    for k, v in changes.items():
        setattr(h, k, v)
    return h


def test_the_store_location_is_documented_and_overridable(store, monkeypatch):
    assert paths.manifest_store_dir() == store.resolve()
    monkeypatch.delenv("KAPPA_MANIFEST_STORE")
    monkeypatch.setenv("XDG_CACHE_HOME", "/tmp/somewhere")
    assert paths.manifest_store_dir() == __import__("pathlib").Path("/tmp/somewhere/kappa/manifests")
    assert "KAPPA_MANIFEST_STORE" in paths.__doc__ and "~/.cache/kappa/manifests" in paths.__doc__


def test_register_then_find_by_hello(store):
    manifest = manifest_module.load(DEFAULT_MANIFEST)
    path = manifest_store.register(DEFAULT_MANIFEST)
    assert path.parent == store.resolve()
    assert path.name.startswith(f"{manifest['spec']['hash32']:08X}-")
    assert json.loads(path.read_text()) == json.loads(DEFAULT_MANIFEST.read_text())
    assert manifest_store.find(hello_of(manifest)) == manifest
    # another parameter table, telemetry layout or generator under the same spec hash: not this one
    for field in ("param_hash", "telemetry_hash", "generator_version"):
        assert manifest_store.find(hello_of(manifest, **{field: getattr(hello_of(manifest), field) ^ 1})) is None
    manifest_store.register(DEFAULT_MANIFEST)     # again: replaced, not duplicated
    assert len(list(store.iterdir())) == 1


def test_an_unknown_hash_says_how_to_get_its_manifest(store):
    from kappa.host.commands.common import UsageError, manifest_for_hello

    manifest = manifest_module.load(DEFAULT_MANIFEST)
    assert manifest_for_hello(hello_of(manifest)) == manifest     # the committed default, store empty
    unknown = hello_of(manifest, spec_hash=0x12345678, spec_name="my_plant")
    with pytest.raises(UsageError) as err:
        manifest_for_hello(unknown)
    text = str(err.value)
    assert "0x12345678" in text and "my_plant" in text and str(store.resolve()) in text
    assert "kappa build --spec my_plant" in text and "--manifest" in text


@pytest.mark.avr
def test_a_build_registers_its_manifest(store):
    from kappa.host import firmware

    build = firmware.build(spec=str(SPECS / "mass_spring_damper.py"))
    manifest = manifest_module.load(build.generated / "kappa_manifest.json")
    assert manifest_store.find(hello_of(manifest)) == manifest


def _kappa(*args, env, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "kappa.host.cli", *args], capture_output=True, text=True,
                          env=env, timeout=timeout, cwd=REPO)


@pytest.mark.avr
def test_own_spec_served_board_needs_only_the_port(store, tmp_path):
    """`kappa serve --spec tests/specs/mass_spring_damper.py --plant`; then param list, a capture
    with torque_limit 0.5 and its plot, each with only --port: they work, and the plot's torque
    limit is the capture's 0.5 N (set before it; the default manifest's lever arm would say
    0.98 N m, the spec's own default is 5 N)."""
    from kappa.host.telemetry_log import read_capture
    from kappa.host.telemetry_plot import limit_in_force

    env = dict(os.environ, KAPPA_MANIFEST_STORE=str(store), PYTHONUNBUFFERED="1")
    env.pop("KAPPA_PORT", None)
    serve = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "serve", "--spec", "tests/specs/mass_spring_damper.py",
                              "--plant", "--tcp", "0", "--eeprom", str(tmp_path / "ee.bin"), "--duration", "200"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    try:
        line = serve.stdout.readline()
        port = re.search(r"socket://127\.0\.0\.1:\d+", line)
        assert port, (line, serve.stderr.read() if serve.poll() is not None else "")
        port = port.group(0)
        listed = _kappa("param", "list", "--json", "--port", port, env=env)
        assert listed.returncode == 0, listed.stderr
        names = [p["name"] for p in json.loads(listed.stdout)["parameters"]]
        assert "torque_limit" in names and "motor_gear_ratio" in names
        limit = _kappa("param", "set", "torque_limit", "0.5", "--port", port, env=env)
        assert limit.returncode == 0, limit.stderr
        out = tmp_path / "run.csv"
        cap = _kappa("telemetry", "capture", "--arm", "--duration", "1",
                     "--out", str(out), "--port", port, env=env)
        assert cap.returncode == 0, cap.stderr
        png = tmp_path / "run.png"
        plot = _kappa("telemetry", "plot", str(out), "--out", str(png), env=env)
        assert plot.returncode == 0, plot.stderr
        assert png.stat().st_size > 10_000
        capture = read_capture(out)
        assert capture.metadata["board.spec_name"] == "mass_spring"
        _, bound = limit_in_force(capture)
        assert np.allclose(bound, 0.5)
    finally:
        serve.terminate()
        serve.wait(timeout=20)
        serve.stdout.close()
        serve.stderr.close()
