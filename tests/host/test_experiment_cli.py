"""`kappa sim|sil|pil EXPERIMENT` as a user runs it: one file, three places, its echo, bad input.

The commands run in-process (`kappa.host.cli.main`), so stdout and stderr are what a shell sees.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from support import SPECS
from kappa.host.cli import main

MSD = SPECS / "mass_spring_damper.py"
MSD_EXPERIMENT = SPECS / "mass_spring_damper.toml"
MSD_UNITS = {"position": "m", "velocity": "m/s", "torque": "N"}


def kappa(capsys, *args) -> tuple[int, str, str]:
    status = main([str(a) for a in args])
    out = capsys.readouterr()
    return status, out.out, out.err


# ----------------------------------------------------------------------------- bad input, one test per kind
def refused(capsys, tmp_path, *args) -> str:
    """Runs a bad command line: exit 2, one line on stderr, no traceback, nothing written."""
    plot, csv = tmp_path / "plots", tmp_path / "out" / "run.csv"
    status, out, err = kappa(capsys, "sim", *args, "--plot", plot, "--csv", csv, "--json")
    assert status == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert out == ""
    assert not plot.exists() and not csv.exists() and not csv.parent.exists()
    return err.strip()


def test_unknown_key(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig12", "--set", "plant.disturbence={kind='none'}")
    assert "plant.disturbence: unknown key; allowed: uncertain, scale, set, initial_state" in err


def test_unknown_key_in_a_file(capsys, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('duration = 1.0\n[reference]\nkind = "step"\namplitude = 0.5\n[sensors]\nencodr = 1\n'
                    '[[controllers]]\nkind = "kappa"\n')
    err = refused(capsys, tmp_path, path)
    assert "sensors.encodr: unknown key; allowed: encoder, gyro, measurement_delay" in err


def test_wrong_type(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig12", "--set", "duration=twenty")
    assert "duration: 'twenty' is not allowed; allowed: a number > 0 and <= 600" in err


def test_value_out_of_range(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig12", "--set", "sample_time=0.5")
    assert "sample_time: 0.5 s is not allowed; allowed: [0.001, 0.02] s (the spec's range of sample_time)" in err


def test_reference_outside_the_spec_ranges(capsys, tmp_path):
    err = refused(capsys, tmp_path, MSD_EXPERIMENT, "--set", "reference.target=0.25")
    assert "reference: point to point 0 -> 0.25 over [0.2, 0.7] s: position spans [0, 0.25] m, outside the" \
           " spec's range [-0.1, 0.1] m" in err
    assert "allowed: a reference within the spec's ranges" in err


def test_unknown_controller_kind(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig12", "--set", "controllers.1.kind=lqr")
    assert "controllers[1].kind: unknown kind 'lqr'; allowed: 'kappa', 'unconstrained', 'weighted', 'nominal'," \
           " 'nmpc', 'backstepping', 'pid'" in err


def test_unknown_spec(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig12", "--spec", "my_motor")
    assert "spec: 'my_motor' is neither a built-in spec nor a file; allowed: lever_arm, damped_pendulum or the" \
           " path of a spec .py file" in err


def test_unknown_experiment(capsys, tmp_path):
    err = refused(capsys, tmp_path, "fig99")
    assert "no experiment 'fig99': not a paper experiment (fig3, fig4, fig5, fig6, fig10, fig11, fig12, fig13)" in err


def test_an_output_path_inside_a_file_is_refused_before_anything_runs(capsys, tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    status, out, err = kappa(capsys, "sim", "fig4", "--plot", tmp_path / "plots", "--csv", blocker / "x.csv")
    assert status == 2 and "afile is a file, not a folder" in err
    assert not (tmp_path / "plots").exists()


# ----------------------------------------------------------------------------- the JSON and the echo
def test_json_keeps_todays_keys_adds_windows_and_echoes_the_experiment(capsys):
    status, out, _ = kappa(capsys, "sim", "fig13", "--set", "duration=3", "--json")
    assert status == 0
    obj = json.loads(out)
    assert {"scenario", "title", "settings", "runs", "claims", "experiment", "units", "spec"} <= set(obj)
    today = {"label", "controller", "rms_error_rad", "max_error_rad", "iae_rad_s", "final_error_rad",
             "settling_time_2pct_s", "peak_torque_nm", "rms_torque_nm", "saturated_fraction", "min_kappa",
             "wall_time_s", "total_wall_time_s", "diverged"}
    run = obj["runs"][0]
    assert today <= set(run) and set(run["windows"]) == {"whole", "after_startup"}
    assert run["windows"]["after_startup"]["from_s"] == 2.0 and run["windows"]["after_startup"]["samples"] == 501
    assert run["sensors_used"] == "encoder (ESO velocity)"
    assert obj["runs"][1]["sensors_used"] == "encoder + gyro"  # backstepping
    assert obj["experiment"]["duration"] == 3.0 and obj["experiment"]["plant"]["scale"] == {"r1": 1.2, "r2": 1.2}
    assert {c["window"] for c in obj["claims"]} == {"whole run", "after start-up, t >= 2 s"}


def echo_reproduces(capsys, tmp_path, command: str, source, *extra) -> None:
    """Run, save the --json output, run that file: the traces (CSV of repr floats) are identical."""
    first, second = tmp_path / "first.csv", tmp_path / "second.csv"
    status, out, err = kappa(capsys, command, source, *extra, "--json", "--csv", first)
    assert status == 0, err
    saved = tmp_path / "run.json"
    saved.write_text(out)
    status, again, _ = kappa(capsys, command, saved, "--json", "--csv", second)
    assert status == 0
    assert first.read_bytes() == second.read_bytes()  # every sample of every run, bit for bit
    a, b = json.loads(out), json.loads(again)
    assert a["experiment"] == b["experiment"] and a["claims"] == b["claims"]
    strip = lambda obj: [{k: v for k, v in r.items() if "wall_time" not in k} for r in obj["runs"]]  # noqa: E731
    assert strip(a) == strip(b)
    echo = tmp_path / "echo.json"  # the echo alone, too
    echo.write_text(json.dumps(a["experiment"]))
    status, third, _ = kappa(capsys, command, echo, "--json")
    assert status == 0 and strip(json.loads(third)) == strip(a)


@pytest.mark.slow
def test_the_echo_reproduces_a_run_in_sim(capsys, tmp_path):
    echo_reproduces(capsys, tmp_path, "sim", "fig13", "--set", "duration=4", "--spec", "damped_pendulum")


@pytest.mark.slow
def test_the_echo_reproduces_a_run_in_sil(capsys, tmp_path):
    echo_reproduces(capsys, tmp_path, "sil", MSD_EXPERIMENT)


@pytest.mark.avr
def test_the_echo_reproduces_a_run_in_pil(capsys, tmp_path):
    echo_reproduces(capsys, tmp_path, "pil", MSD_EXPERIMENT, "--set", "duration=1.2", "--set", "windows.named={}")


# ----------------------------------------------------------------------------- a plant in metres and newtons
def check_linear_plant_output(capsys, tmp_path, command: str, *extra) -> dict:
    status, out, err = kappa(capsys, command, MSD_EXPERIMENT, *extra, "--json", "--plot", tmp_path)
    assert status == 0, err
    obj = json.loads(out)
    assert obj["units"] == MSD_UNITS and obj["spec"]["name"] == "mass_spring"
    for run in obj["runs"]:
        assert {"rms_error_m", "max_error_m", "iae_m_s", "peak_torque_n", "rms_torque_n"} <= set(run)
        assert not any(k.endswith(("_rad", "_nm")) for k in run)
        assert run["peak_torque_n"] <= 5.0
        assert set(run["windows"]) == {"whole", "after_startup", "loaded"}
    assert (tmp_path / "mass_spring_damper.png").stat().st_size > 10_000
    status, table, _ = kappa(capsys, command, MSD_EXPERIMENT, *extra)
    assert status == 0 and "[m]" in table and "[N]" in table and "[rad]" not in table and "N m" not in table
    return obj


def test_a_linear_plant_runs_its_own_experiment_in_sim(capsys, tmp_path):
    obj = check_linear_plant_output(capsys, tmp_path, "sim")
    kappa_run = obj["runs"][0]
    assert kappa_run["implementation"] == "python" and kappa_run["sensors_used"] == "encoder (ESO velocity)"
    assert kappa_run["rms_error_m"] < 0.005  # a 5 cm move tracked to a few mm


@pytest.mark.slow
def test_a_linear_plant_runs_its_own_experiment_in_sil(capsys, tmp_path):
    sil = check_linear_plant_output(capsys, tmp_path, "sil")
    assert sil["runs"][0]["implementation"] == "float_c"
    status, out, _ = kappa(capsys, "sim", MSD_EXPERIMENT, "--json")
    python = json.loads(out)
    # float32 C against the float64 reference on the same experiment: within 1 % of the RMS error
    assert sil["runs"][0]["rms_error_m"] == pytest.approx(python["runs"][0]["rms_error_m"], rel=1e-2)


@pytest.mark.avr
def test_a_linear_plant_runs_its_own_experiment_in_pil(capsys, tmp_path):
    """The firmware generated for the linear plant on the emulated board: PIL equals SIL bit for bit."""
    short = ("--set", "duration=1.6", "--set", "windows.named.loaded=[1.5, 1.6]")
    pil = check_linear_plant_output(capsys, tmp_path, "pil", *short)
    assert pil["runs"][0]["implementation"] == "board"
    status, out, _ = kappa(capsys, "sil", MSD_EXPERIMENT, *short, "--json")
    sil = json.loads(out)
    strip = lambda r: {k: v for k, v in r.items() if "wall_time" not in k and k != "implementation"}  # noqa: E731
    assert [strip(r) for r in pil["runs"]] == [strip(r) for r in sil["runs"]]


# ----------------------------------------------------------------------------- the paper's figures on other plants
@pytest.mark.slow
@pytest.mark.parametrize("spec", ["damped_pendulum", str(MSD)])
@pytest.mark.parametrize("name", ["fig10", "fig11", "fig12", "fig13"])
def test_figs_10_to_13_run_for_other_plants(capsys, name, spec):
    status, out, err = kappa(capsys, "sim", name, "--spec", spec, "--json")
    assert status == 0, err
    obj = json.loads(out)
    units = MSD_UNITS if spec.endswith(".py") else {"position": "rad", "velocity": "rad/s", "torque": "N m"}
    assert obj["units"] == units
    position = "m" if spec.endswith(".py") else "rad"
    for run in obj["runs"]:
        assert run["diverged"] == 0.0 and np.isfinite(run[f"rms_error_{position}"])
        assert run[f"rms_error_{position}"] < 0.05 * (0.1 if spec.endswith(".py") else np.pi)
    assert obj["claims"] and all(c["window"] for c in obj["claims"])
    declared = {"damped_pendulum": {"m": 1.1, "l": 1.05, "c": 1.5, "F_c": 1.5}}.get(spec, {"m": 1.1, "c": 1.3, "k": 1.2})
    assert obj["experiment"]["plant"]["scale"] == pytest.approx(declared, rel=1e-15)


def test_a_diverged_run_exits_non_zero_and_says_when(capsys):
    """fig3's unconstrained law against a plant 100x lighter than its model: the loop gain is 100x
    the design's and the sampled loop blows up; the JSON still comes (with diverged = 1), exit 1."""
    status, out, err = kappa(capsys, "sim", "fig3", "--h", "0.05", "--set", "plant.scale={m1 = 0.01, m2 = 0.01}",
                             "--json")
    assert status == 1
    assert json.loads(out)["runs"][0]["diverged"] == 1.0
    assert err.strip().splitlines() == ["kappa sim: error: run 'h=0.05' of fig3 diverged at t = 0.712 s (the plant"
                                        " state was no longer finite)"]


@pytest.mark.slow
def test_one_experiment_compares_the_python_law_the_float_c_and_the_fixed_c(capsys, tmp_path):
    """Three implementations of one law side by side in `kappa sim` (fig4's h = 0.2 run, 1 s): the
    float32 C within 1e-4 rad RMS of float64 (exact sensors), the fixed-point C within 2 %."""
    path = tmp_path / "three.toml"
    path.write_text('duration = 1.0\nposition_scale = "range"\n[reference]\nkind = "step"\n'
                    '[sensors]\nencoder = { kind = "perfect" }\ngyro = { kind = "rate" }\n'
                    + "".join(f'[[controllers]]\nkind = "kappa"\nlabel = "{impl}"\nimplementation = "{impl}"\n'
                              for impl in ("python", "float_c", "fixed_c")))
    status, out, err = kappa(capsys, "sim", path, "--json", "--csv", tmp_path / "three.csv")
    assert status == 0, err
    runs = {r["label"]: r for r in json.loads(out)["runs"]}
    assert [r["implementation"] for r in runs.values()] == ["python", "float_c", "fixed_c"]
    import csv

    rows = list(csv.DictReader((tmp_path / "three.csv").open()))
    x1 = {impl: np.array([float(r["x1"]) for r in rows if r["run"] == impl]) for impl in runs}
    assert float(np.sqrt(np.mean((x1["float_c"] - x1["python"]) ** 2))) <= 1e-4
    assert runs["fixed_c"]["rms_error_rad"] == pytest.approx(runs["python"]["rms_error_rad"], rel=0.02)
