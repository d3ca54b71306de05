"""generate_fixed: the files it writes, the manifest fragment, determinism, the float files kept."""

import json

import pytest

from kappa.codegen import paths
from kappa.codegen import generate as gen
from kappa.codegen.fixed.backend import FILES, format_report, generate_fixed
from kappa.codegen.fixed.backend import cached_build


@pytest.fixture(scope="module")
def report_and_dir(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("fixed")
    gen.generate(spec, out_dir=out)  # the float back end's files first
    before = {p.name: p.read_text() for p in out.iterdir()}
    report = generate_fixed(spec, out_dir=out)
    return report, out, before


def test_writes_its_files_and_leaves_the_float_ones(report_and_dir):
    report, out, before = report_and_dir
    for name in FILES:
        assert (out / name).is_file()
    for name, text in before.items():
        assert (out / name).read_text() == text, f"{name} was modified"


def test_manifest_fragment_states_the_bounds(spec, report_and_dir):
    report, out, _ = report_and_dir
    doc = json.loads((out / "kappa_fixed.json").read_text())
    assert doc == json.loads(json.dumps(report))
    b = doc["bounds"]
    for key in ("u", "u_float_api", "u_unc"):
        assert b[key]["all"] >= b[key]["default"] > 0
    assert len(b["state"]) == 3 and len(b["estimate"]) == 3
    for s in b["state"]:
        assert s["total_bound"]["all"] >= s["arithmetic_bound"]["all"]
    assert doc["overflow"]["proved"] is True
    assert doc["spec"]["hash"] == spec.hash
    assert {"where", "why"} <= set(doc["saturating_arithmetic"][0])
    assert doc["files"].keys() == {"kappa_controller_fixed.c", "kappa_controller_fixed.h"}


@pytest.mark.slow
def test_generation_is_deterministic(spec):
    from kappa.codegen.fixed.backend import render_fixed

    a = cached_build(spec).files
    b = render_fixed(spec).files
    assert a == b


def test_committed_fixed_sources_are_up_to_date(spec):
    """firmware/generated holds the fixed-point files too, so PlatformIO's [env:uno_fixed] and
    `make -C firmware NUMERIC=fixed` build without Python."""
    for name, text in cached_build(spec).files.items():
        path = paths.GENERATED_DIR / name
        assert path.is_file() and path.read_text() == text, \
            f"{name}: run `kappa generate --numeric fixed` and commit firmware/generated"


def test_header_has_the_float_api_and_the_integer_entry_point(report_and_dir):
    _, out, _ = report_and_dir
    h = (out / "kappa_controller_fixed.h").read_text()
    for name in ("kappa_params_init", "kappa_param_set", "kappa_state_init", "kappa_step(",
                 "kappa_step_q(", "kappa_input_to_q(", "kappa_output_from_q(", "kappa_reduction_factor",
                 "KAPPA_FIXED_U_BOUND", "KAPPA_Q_Y_FRAC", "KAPPA_Q_U_FRAC", '#include "kappa_config.h"',
                 "DO NOT EDIT"):
        assert name in h
    c = (out / "kappa_controller_fixed.c").read_text()
    assert "int64_t" not in c and "long long" not in c
    start = c.index("kappa_step_q(kappa_q_t")
    step = c[start:c.index("\n}\n", start)]
    assert "float" not in step  # no float in the integer step


def test_format_report_prints_the_bound(report_and_dir):
    report, _, _ = report_and_dir
    text = format_report(report)
    assert "|u - u_real| <=" in text and "overflow: none (proved)" in text
