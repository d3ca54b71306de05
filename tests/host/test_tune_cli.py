"""`kappa tune` as a user runs it: the JSON object, the tuned experiment and plots, bad input, --apply.

The commands run in-process (`kappa.host.cli.main`), so stdout and stderr are what a shell sees.
"""

from __future__ import annotations

import json

import pytest

from kappa.host.cli import main
from kappa.sim.experiment import load_experiment
from support import SPECS
from support.firmware import f32

MSD = """
spec = "{spec}"
duration = 0.8
[windows]
startup = 0.2
[reference]
kind = "harmonic"
amplitude = 0.03
frequency_hz = 1.0
[plant]
disturbance = {{ kind = "sine", amplitude = 2.0, omega_rad_s = 6.0 }}
[sensors]
encoder = {{ kind = "quantised", resolution = 1e-5 }}
gyro = {{ kind = "none" }}
[[controllers]]
kind = "kappa"
{tune}
"""

TUNE = """
[tune]
samples = 4
trials = 3
tunables = { prediction_time = [0.02, 0.3], observer_eps = [0.005, 0.1] }
[tune.uncertainty]
physical = { m = { kind = "uniform", low = 0.8, high = 1.2 }, k = { kind = "uniform", low = 0.8, high = 1.2 } }
disturbance_amplitude = { kind = "uniform", low = 0.0, high = 4.0 }
[tune.constraints]
saturated_fraction = 0.1
rms_torque = 4.0
torque_variation = 1000.0
"""

LEVER = """
spec = "lever_arm"
duration = 0.6
[windows]
startup = 0.2
[reference]
kind = "multisine"
frequencies_hz = [0.2, 0.5]
[sensors]
encoder = { kind = "quantised", counts_per_revolution = 1200 }
[[controllers]]
kind = "kappa"
[tune]
samples = 3
trials = 2
tunables = { prediction_time = [0.1, 0.4], observer_eps = [0.01, 0.05] }
[tune.uncertainty]
physical = { r1 = { kind = "uniform", low = 0.8, high = 1.2 }, r2 = { kind = "uniform", low = 0.8, high = 1.2 } }
"""


def kappa(capsys, *args) -> tuple[int, str, str]:
    try:
        status = main([str(a) for a in args])
    except SystemExit as exc:  # argparse's usage errors end the parse with exit status 2
        status = exc.code
    out = capsys.readouterr()
    return status, out.out, out.err


def msd_file(tmp_path, tune=TUNE):
    path = tmp_path / "msd.toml"
    path.write_text(MSD.format(spec=SPECS / "mass_spring_damper.py", tune=tune))
    return path


def test_json_object_tuned_experiment_and_plots(capsys, tmp_path):
    path = msd_file(tmp_path)
    out_file, plots = tmp_path / "tuned.json", tmp_path / "plots"
    status, out, err = kappa(capsys, "tune", path, "--json", "--out", out_file, "--plot", plots, "--result",
                             tmp_path / "result.json")
    assert status == 0, err
    assert len(out.strip().splitlines()) == 1
    obj = json.loads(out)
    assert set(obj["tuned"]) == {"prediction_time", "observer_eps"}
    for name, (low, high) in obj["bounds"].items():
        assert low <= obj["tuned"][name] <= high
    assert obj["objective"]["default"] > 0 and obj["objective"]["tuned"] > 0
    assert obj["objective"]["name"] == "p95_rms_error_m" and obj["objective"]["window"] == "after_startup"
    for name in ("saturated_fraction", "rms_torque", "torque_variation", "observer_stable"):
        assert isinstance(obj["constraints"][name]["value"], float), name
    assert obj["samples"] == 4 and obj["trials"] == 3 and len(obj["history"]) == 3
    assert obj["seed"] == 0 and obj["fresh_seed"] == 1
    assert json.loads((tmp_path / "result.json").read_text())["tuned"] == obj["tuned"]
    # the tuned experiment runs with kappa sim, with the tuned values in its one controller
    tuned = load_experiment(out_file)
    assert len(tuned.config.controllers) == 1 and tuned.config.tune is None
    for name, value in obj["tuned"].items():
        assert tuned.config.controllers[0].tunables[name] == value
    status, sim_out, err = kappa(capsys, "sim", out_file, "--json")
    assert status == 0, err
    for name in ("pareto.png", "distributions.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same seed again, with the numbers on the command line: the same object
    status, again, err = kappa(capsys, "tune", path, "--json", "--trials", "3", "--samples", "4", "--seed", "0")
    assert json.loads(again)["history"] == obj["history"]


def test_text_summary_and_overrides(capsys, tmp_path):
    path = msd_file(tmp_path)
    status, out, err = kappa(capsys, "tune", path, "--trials", "2", "--samples", "3", "--objective", "p50:whole",
                             "--tunable", "prediction_time=0.05:0.2", "--constraint", "rms_torque=3.5")
    assert status == 0, err
    assert "prediction_time" in out and "observer_eps" not in out.split("objective")[0]
    assert "objective p50_rms_error_m (whole)" in out
    assert "constraint rms_torque" in out and "limit 3.5" in out


def refused(capsys, tmp_path, *args, needs=None) -> str:
    """A bad command line: exit 2, one line on stderr, no traceback, nothing written."""
    plots = tmp_path / "plots"
    status, out, err = kappa(capsys, "tune", *args, "--plot", plots)
    assert status == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert out == "" and not plots.exists()
    return err.strip()


@pytest.mark.parametrize("extra, message", [
    (["--tunable", "prediction_tim=0.1:0.2"], "tune.tunables.prediction_tim: not a tunable of spec 'mass_spring'"),
    (["--tunable", "prediction_time=0.001:0.2"], "tune.tunables.prediction_time: 0.001 s is not allowed"),
    (["--tunable", "sample_time=0.001:0.002"], "tune.tunables.sample_time"),
    (["--tunable", "prediction_time"], "--tunable prediction_time: expected NAME=LOW:HIGH"),
    (["--constraint", "chatter=3"], "tune.constraints.chatter"),
    (["--objective", "q95"], "--objective q95: expected pNN"),
    (["--objective", "p95:nowhere"], "tune.objective.window: 'nowhere' is not allowed; allowed: whole, after_startup"),
    (["--set", "tune.uncertainty.physical.mass={kind='uniform', low=0.8, high=1.2}"],
     "tune.uncertainty.physical.mass: not a physical parameter"),
    (["--set", "tune.uncertainty.physical.m={kind='uniform', low=1.2, high=0.8}"], "low 1.2 > high 0.8"),
    (["--set", "tune.uncertainty.disturbance_omega={kind='uniform', low=1, high=2}", "--set",
      "plant.disturbance={kind='step', amplitude=1.0}"], "disturbance_omega: the plant's disturbance is 'step'"),
    (["--save"], "--save saves what --apply sets"),
    (["--workers", "0"], "--workers: 0 is not allowed; allowed: 1 or more"),
])
def test_bad_input_is_one_line(capsys, tmp_path, extra, message):
    err = refused(capsys, tmp_path, msd_file(tmp_path), *extra)
    assert message in err, err


def test_experiment_without_tune_table(capsys, tmp_path):
    err = refused(capsys, tmp_path, msd_file(tmp_path, tune=""))
    assert "has no [tune] table" in err


def test_apply_innovation_limit_refused_before_work(capsys, tmp_path):
    err = refused(capsys, tmp_path, msd_file(tmp_path), "--tunable", "innovation_limit=0.001:0.01", "--apply",
                  "--port", "sim")
    assert "innovation_limit is fixed when the firmware is generated" in err


@pytest.mark.avr
def test_apply_sets_the_tuned_values_on_the_emulated_board(capsys, tmp_path):
    """--apply --port sim --save, then `kappa param get` on a fresh boot of the same EEPROM: the board
    holds the tuned values as the float32 it stores."""
    path = tmp_path / "lever.toml"
    path.write_text(LEVER)
    eeprom = tmp_path / "e.bin"
    status, out, err = kappa(capsys, "tune", path, "--json", "--apply", "--save", "--port", "sim", "--eeprom", eeprom)
    assert status == 0, err
    obj = json.loads(out)
    assert set(obj["applied"]) == {"prediction_time", "observer_eps"}
    for name, value in obj["tuned"].items():
        assert obj["applied"][name] == f32(value)
        status, got, err = kappa(capsys, "param", "get", name, "--port", "sim", "--eeprom", eeprom, "--json")
        assert status == 0, err
        assert json.loads(got)["value"] == f32(value)
