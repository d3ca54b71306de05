"""`kappa sim` as a user runs it: one JSON object, one-line errors, nothing half-written."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def kappa(*args):
    return subprocess.run([sys.executable, "-m", "kappa.host.cli", *args], capture_output=True, text=True)


def test_list_names_every_paper_experiment():
    out = kappa("sim", "--list")
    assert out.returncode == 0
    for name in ("fig3", "fig4", "fig5", "fig6", "fig10", "fig11", "fig12", "fig13"):
        assert name in out.stdout


def test_json_is_exactly_one_object_with_the_documented_keys(tmp_path):
    out = kappa("sim", "fig4", "--json", "--duration", "0.5", "--plot", str(tmp_path), "--csv",
                str(tmp_path / "fig4.csv"))
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)  # fails on anything but one JSON document
    assert obj["scenario"] == "fig4"
    keys = {"label", "controller", "rms_error_rad", "max_error_rad", "peak_torque_nm", "rms_torque_nm",
            "saturated_fraction", "wall_time_s"}
    assert len(obj["runs"]) == 2 and all(keys <= set(r) for r in obj["runs"])
    assert (tmp_path / "fig4.png").stat().st_size > 10_000
    lines = (tmp_path / "fig4.csv").read_text().splitlines()
    assert lines[0].startswith("run,t,x1") and len(lines) == 1 + 2 * 251


def test_override_applies(tmp_path):
    out = kappa("sim", "fig4", "--json", "--duration", "0.5", "--h", "0.3")
    runs = json.loads(out.stdout)["runs"]
    assert [r["label"] for r in runs] == ["h=0.3"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["sim", "fig99"], "no experiment 'fig99': not a paper experiment (fig3, fig4"),
        (["sim", "fig4", "--h", "5"], "tunables.prediction_time: 5 s is not allowed; allowed: [0.02, 1] s"),
        (["sim", "fig4", "--duration", "-1"], "duration: -1.0 is not allowed; allowed: a number > 0 and <= 600"),
        (["sim", "fig4", "--spec", "nowhere.py"], "is neither a built-in spec nor a file; allowed: lever_arm"),
    ],
)
def test_bad_input_is_one_line_and_nonzero(args, message):
    out = kappa(*args)
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert message in out.stderr
