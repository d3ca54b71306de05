"""The disk cache of fixed-point builds (codegen.fixed.cache): keyed by every input, read back
whole, safe under concurrent processes, and a corrupt or foreign entry is rebuilt.

The builds stored here are real ones (the default design, from `cached_build`); the render
function handed to the cache counts its calls, so a test can tell a hit from a rebuild.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import cache
from kappa.codegen.fixed.backend import FixedBuild, cached_build
from kappa.codegen.fixed.design import FixedOptions
from kappa.codegen.spec import Tunable


@pytest.fixture(scope="module")
def build(spec) -> FixedBuild:
    return cached_build(spec)


class CountingRender:
    """A render function that returns a given build and counts how often it is asked."""

    def __init__(self, build: FixedBuild) -> None:
        self.build, self.calls = build, 0

    def __call__(self, spec, options, fixed) -> FixedBuild:
        self.calls += 1
        return FixedBuild(self.build.files, self.build.report, self.build.design, self.build.context)


def _key(spec, options=None, fixed=None):
    return cache.key_of(spec, (options or ControllerOptions()).validate(), fixed or FixedOptions())


def test_the_key_changes_with_every_input(spec, monkeypatch):
    base = _key(spec)
    assert base == _key(spec)  # and is stable
    others = {
        "options": _key(spec, ControllerOptions(model_assisted=True)),
        "innovation limit": _key(spec, ControllerOptions(innovation_limit=0.1)),
        "fixed options": _key(spec, fixed=FixedOptions(u_budget_fraction=0.02)),
        "splits": _key(spec, fixed=FixedOptions(splits={"prediction_time": 4})),
    }
    t = spec.tunable("prediction_time")
    wider = replace(spec, tunables=tuple(replace(x, max=1.5) if x.name == t.name else x for x in spec.tunables))
    assert isinstance(wider.tunables[0], Tunable)
    others["a tunable bound"] = _key(wider)
    monkeypatch.setattr(cache, "generator_sources_hash", lambda: "0" * 64)
    others["the generator's sources"] = _key(spec)
    monkeypatch.undo()
    from kappa.codegen import backends

    monkeypatch.setattr(backends, "GENERATOR_VERSION", backends.GENERATOR_VERSION + ".1")
    others["the generator version"] = _key(spec)
    for what, key in others.items():
        assert key != base, what
    assert len(set(others.values())) == len(others)


def test_the_sources_hash_follows_the_generator_files(tmp_path, monkeypatch):
    (tmp_path / "fixed").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "fixed" / "t.j2").write_text("[[ x ]]\n")
    monkeypatch.setattr(cache.paths, "CODEGEN_DIR", tmp_path)
    hashes = []
    for change in (None, lambda: (tmp_path / "a.py").write_text("x = 2\n"),
                   lambda: (tmp_path / "fixed" / "t.j2").write_text("[[ y ]]\n"),
                   lambda: (tmp_path / "README.md").write_text("not a source\n")):
        if change:
            change()
        cache.generator_sources_hash.cache_clear()
        hashes.append(cache.generator_sources_hash())
    cache.generator_sources_hash.cache_clear()
    assert hashes[0] != hashes[1] != hashes[2] and hashes[3] == hashes[2]


def test_a_second_build_reads_the_entry_whole(spec, build, tmp_path):
    render = CountingRender(build)
    options, fixed = ControllerOptions().validate(), FixedOptions()
    first, hit1 = cache.cached_fixed_build(spec, options, fixed, render, root=tmp_path)
    second, hit2 = cache.cached_fixed_build(spec, options, fixed, render, root=tmp_path)
    assert (hit1, hit2, render.calls) == (False, True, 1)
    assert second.cached_from is not None and second.cached_from.parent == tmp_path
    assert second.files == build.files and second.report == build.report and second.context == build.context
    # the restored design answers as the computed one, from what was stored
    a, b = build.design, second.design
    assert b.chosen.program.nodes == a.chosen.program.nodes
    assert b.chosen.program.state_formats == a.chosen.program.state_formats
    u = a.u_node(a.chosen.program)
    np.testing.assert_array_equal(b.chosen.errors.bound(u), a.chosen.errors.bound(u))
    assert b.accumulated_u_error(b.chosen) == a.accumulated_u_error(a.chosen)
    assert b.state_ranges == a.state_ranges and b.n_boxes == a.n_boxes
    assert not list(tmp_path.glob("*.tmp"))  # written under a temporary name, then renamed


def _corrupt(path: Path, how: str) -> None:
    blob = path.read_bytes()
    head, _, payload = blob.partition(b"\n")
    if how == "truncated":
        path.write_bytes(blob[: len(blob) // 2])
    elif how == "flipped byte":
        i = len(head) + 1 + len(payload) // 3
        path.write_bytes(blob[:i] + bytes([blob[i] ^ 0x55]) + blob[i + 1:])
    elif how == "foreign key":
        parts = head.split(b" ")
        path.write_bytes(b" ".join([parts[0], b"f" * 64, parts[2]]) + b"\n" + payload)
    elif how == "other format":
        path.write_bytes(b"something-else 1 2\n" + payload)
    elif how == "not a pickle":
        import hashlib

        junk = b"\x80\x05this is not a pickle"
        parts = head.split(b" ")
        path.write_bytes(b" ".join([parts[0], parts[1], hashlib.sha256(junk).hexdigest().encode()]) + b"\n" + junk)
    elif how == "wrong shape":
        cache.write(path, head.split(b" ")[1].decode(), {"build": "no", "design": {}})
    elif how == "empty":
        path.write_bytes(b"")


@pytest.mark.parametrize("how", ["truncated", "flipped byte", "foreign key", "other format", "not a pickle",
                                 "wrong shape", "empty"])
def test_a_corrupt_or_foreign_entry_is_ignored_and_rebuilt(spec, build, tmp_path, how):
    render = CountingRender(build)
    options, fixed = ControllerOptions().validate(), FixedOptions()
    cache.cached_fixed_build(spec, options, fixed, render, root=tmp_path)
    (path,) = tmp_path.glob("*.pkl")
    _corrupt(path, how)
    again, hit = cache.cached_fixed_build(spec, options, fixed, render, root=tmp_path)
    assert (hit, render.calls) == (False, 2)
    assert again.files == build.files
    third, hit = cache.cached_fixed_build(spec, options, fixed, render, root=tmp_path)  # the entry was replaced
    assert (hit, render.calls) == (True, 2) and third.files == build.files


def _racer(root: str, log: str, results: str, i: int) -> None:
    """One of several processes asking for the same entry at once (multiprocessing target)."""
    import time

    def slow_build():
        with open(log, "a") as f:
            f.write(f"{i}\n")
        time.sleep(0.5)
        return {"payload": list(range(1000)), "by": "the first"}

    path = Path(root) / "entry.pkl"
    payload, hit = cache.load_or_build(path, "k" * 64, slow_build, lambda p: isinstance(p, dict))
    with open(results, "a") as f:
        f.write(f"{payload['by']} {int(hit)} {sum(payload['payload'])}\n")


def test_concurrent_processes_build_an_entry_once(tmp_path):
    log, results = tmp_path / "builds.log", tmp_path / "results.txt"
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_racer, args=(str(tmp_path), str(log), str(results), i)) for i in range(6)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert all(p.exitcode == 0 for p in procs)
    assert len(log.read_text().split()) == 1  # one builder; the others waited and read its entry
    lines = results.read_text().splitlines()
    assert len(lines) == 6 and all(line.startswith("the first") and line.endswith(str(sum(range(1000))))
                                   for line in lines)
    assert sorted(line.split()[2] for line in lines) == ["0"] + ["1"] * 5
    assert not list(tmp_path.glob("*.tmp"))


def test_the_folder_keeps_the_newest_entries(tmp_path, monkeypatch):
    """The KEEP newest entries stay; a temporary file a killed writer left an hour ago goes, one
    being written now stays."""
    import time

    monkeypatch.setattr(cache, "KEEP", 3)
    stale, fresh = tmp_path / "e0.pkl.x.tmp", tmp_path / "e1.pkl.y.tmp"
    stale.write_bytes(b"half")
    fresh.write_bytes(b"half")
    os.utime(stale, (time.time() - 7200, time.time() - 7200))
    for i in range(5):
        path = tmp_path / f"e{i}.pkl"
        cache.write(path, f"{i:064d}", {"i": i})
        os.utime(path, (1000 + i, 1000 + i))
    assert sorted(p.name for p in tmp_path.glob("*.pkl")) == ["e2.pkl", "e3.pkl", "e4.pkl"]
    assert not stale.exists() and fresh.exists()
    assert cache.read(tmp_path / "e4.pkl", f"{4:064d}") == {"i": 4}


def test_generate_reuses_the_cached_design(spec, build, tmp_path):
    """`kappa generate --numeric fixed` in another process, with the entry in its build folder,
    reads it (and says so) and writes the same files as the build it holds."""
    options, fixed = ControllerOptions().validate(), FixedOptions()
    root = tmp_path / "build" / "fixed_design"
    cache.write(cache.entry_path(spec.name, cache.key_of(spec, options, fixed), root), cache.key_of(spec, options, fixed),
                {"build": {"files": build.files, "report": build.report, "context": build.context},
                 "design": cache.design_state(build.design)})
    out = tmp_path / "out"
    env = dict(os.environ, KAPPA_BUILD_DIR=str(tmp_path / "build"))
    res = subprocess.run([sys.executable, "-m", "kappa.host.cli", "generate", "--numeric", "fixed", "--out", str(out)],
                         capture_output=True, text=True, env=env, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "fixed-point design read from the cache" in res.stderr
    assert res.stdout.strip().splitlines()[-1].startswith("verdict: ") and res.stdout.strip().endswith(": meets")
    for name, text in build.files.items():
        assert (out / name).read_text() == text


@pytest.mark.slow
def test_the_bench_times_cold_and_warm_generation_side_by_side():
    """`kappa bench --json`'s generate section (host.commands.bench.generate_benchmark): float,
    cold and warm fixed-point generation measured in one run; the warm run wrote the same files
    and a whole `kappa generate` process read the entry. Times are reported, not asserted."""
    from kappa.host.commands.bench import generate_benchmark

    g = generate_benchmark("lever_arm")
    for key in ("float_s", "fixed_cold_s", "fixed_warm_s", "fixed_cold_cpu_s", "fixed_warm_cpu_s",
                "fixed_warm_process_s"):
        assert isinstance(g[key], float) and g[key] > 0, key
    assert g["fixed_warm_same_files"] is True and g["fixed_warm_process_read_the_cache"] is True
    assert g["targets"]["fixed_cold_met"] == (g["fixed_cold_s"] <= g["targets"]["fixed_cold_s_max"])
