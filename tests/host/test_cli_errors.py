"""Every subcommand, given a bad command line: one line on stderr naming the argument and the
reason, the documented exit status (kappa --help), no traceback, and no file left behind.

The cases run in this process through `cli.main` (the same edge as the `kappa` script: every
exception it does not turn into a line would fail the test with its traceback); a few run as
real processes, for what only a process shows (a closed stdout, the help text)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from kappa.host import cli

USAGE, RUNTIME = cli.EXIT_USAGE, cli.EXIT_RUNTIME
#: a folder no one can create files in, root included (os.access says yes to root everywhere)
UNWRITABLE = "/proc/kappa-no-such-dir"

avr = pytest.mark.avr

# (argv, exit status, what the one line must say); "afile" is a regular file in the working folder
CASES = [
    # sim: outputs inside a file, unwritable, a PNG that must not be left behind, numbers
    (["sim", "fig4", "--csv", "afile/x.csv"], USAGE, "--csv afile/x.csv: afile is a file, not a folder"),
    (["sim", "fig12", "--plot", "pngs", "--csv", "afile/x.csv"], USAGE, "--csv afile/x.csv"),
    (["sim", "fig4", "--plot", "afile"], USAGE, "--plot afile: exists and is not a folder"),
    (["sim", "fig4", "--report", UNWRITABLE], USAGE, f"--report {UNWRITABLE}: cannot write into /proc"),
    (["sim", "fig4", "--h", "nan"], USAGE, "tunables.prediction_time: nan is not allowed; allowed: a number"),
    (["sim", "fig4", "--duration", "-1"], USAGE, "duration: -1.0 is not allowed; allowed: a number > 0 and <= 600"),
    (["sim", "fig4", "--ts", "1e9"], USAGE, "sample_time"),
    (["sim", "fig99"], USAGE, "no experiment 'fig99': not a paper experiment"),
    # sil and pil share the scenario arguments
    (["sil", "fig4", "--csv", "afile/x.csv"], USAGE, "--csv afile/x.csv"),
    (["sil", "fig4", "--eps", "-1"], USAGE, "observer_eps"),
    (["pil", "fig4", "--baud", "-5"], USAGE, "argument --baud: -5 is out of range"),
    (["pil", "fig4", "--duration", "nan"], USAGE, "duration: nan is not allowed"),
    # generate and build
    (["generate", "--out", "afile/x"], USAGE, "--out afile/x: afile is a file, not a folder"),
    (["generate", "--out", UNWRITABLE], USAGE, f"--out {UNWRITABLE}: cannot write into /proc"),
    (["generate", "--innovation-limit", "nan"], USAGE, "argument --innovation-limit"),
    (["generate", "--spec", "nowhere.py"], USAGE, "no spec 'nowhere.py'"),
    (["build", "--out", "afile/x"], USAGE, "--out afile/x: afile is a file, not a folder"),
    (["build", "--baud", "-5"], USAGE, "argument --baud: invalid choice"),
    # flash
    (["flash"], USAGE, "the following arguments are required: --port"),
    (["flash", "--port", "/dev/ttyACM7", "--hex", "afile/x.hex", "--dry-run"], RUNTIME, "no HEX file afile/x.hex"),
    # telemetry capture: checked before any board is opened
    (["telemetry", "capture", "--port", "sim", "--out", "afile/x.csv"], USAGE, "--out afile/x.csv: afile is a file"),
    (["telemetry", "capture", "--port", "sim", "--out", f"{UNWRITABLE}/x.mcap"], USAGE, "cannot write into /proc"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.txt"], USAGE, "must end in .csv or .mcap"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--duration", "nan"], USAGE,
     "argument --duration: nan is not a finite number"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--duration", "-1"], USAGE,
     "argument --duration: -1 is out of range (allowed: 0 < x <= 86400 s)"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--baud", "-5"], USAGE, "argument --baud"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--set", "torque_limit=nan@1"], USAGE,
     "--set 'torque_limit=nan@1': the value must be a finite number"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--set", "torque_limit=0.5@-1"], USAGE,
     "the time after @ is a number of seconds"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--inject", "explode@1"], USAGE,
     "ACTION one of hang, poison, stall"),
    (["telemetry", "capture", "--port", "sim", "--out", "x.csv", "--eeprom", f"{UNWRITABLE}/e.bin"], USAGE,
     "--eeprom"),
    (["telemetry", "capture", "--out", "x.csv"], USAGE, "no port: give --port"),
    # telemetry plot
    (["telemetry", "plot", "missing.csv"], USAGE, "no such capture file: missing.csv"),
    (["telemetry", "plot", "cap.csv", "--out", "afile/x.png"], USAGE, "--out afile/x.png: afile is a file"),
    (["telemetry", "plot", "cap.csv", "--out", f"{UNWRITABLE}/x.png"], USAGE, "cannot write into /proc"),
    (["telemetry", "plot", "cap.csv", "--torque-limit", "nan"], USAGE, "argument --torque-limit: nan is not a finite"),
    (["telemetry", "plot", "cap.csv", "--torque-limit", "-1"], USAGE, "argument --torque-limit: -1 is out of range"),
    (["telemetry", "plot", "junk.mcap"], RUNTIME, "not an MCAP file"),
    # param: the command line first, then what the board refuses
    (["param", "get", "--port", "sim"], USAGE, "needs a parameter name"),
    (["param", "save", "prediction_time", "--port", "sim"], USAGE, "takes no parameter name"),
    (["param", "list", "--port", "sim", "--baud", "-5"], USAGE, "argument --baud: -5 is out of range"),
    (["param", "list", "--port", "sim", "--eeprom", f"{UNWRITABLE}/e.bin"], USAGE, f"--eeprom {UNWRITABLE}/e.bin"),
    (["param", "list", "--port", "sim", "--eeprom", "afile/e.bin"], USAGE, "--eeprom afile/e.bin: afile is a file"),
    (["param", "list", "--port", "sim", "--plant", "--plant-disturbance", "nan", "1"], USAGE,
     "argument --plant-disturbance: nan is not a finite number"),
    (["param", "list", "--port", "sim", "--plant", "--plant-scale", "r1=inf"], USAGE, "the factor must be in (0, 100)"),
    (["param", "list"], USAGE, "no port: give --port"),
    (["param", "list", "--port", "/dev/ttyKAPPA0"], RUNTIME, "no serial port /dev/ttyKAPPA0"),
    pytest.param(["param", "set", "torque_limit", "1e39", "--port", "sim"], USAGE,
                 "torque_limit = 1e+39 refused: out_of_range (beyond the float32", marks=avr),
    pytest.param(["param", "set", "torque_limit", "nan", "--port", "sim"], USAGE,
                 "torque_limit = nan refused: not_finite", marks=avr),
    pytest.param(["param", "set", "torque_limit", "-0.5", "--port", "sim"], USAGE,
                 "torque_limit = -0.5 refused: out_of_range (the board keeps 0.98); allowed [0, 0.98] N m", marks=avr),
    pytest.param(["param", "get", "nope", "--port", "sim"], USAGE, "no parameter 'nope'; known:", marks=avr),
    # serve
    (["serve", "--duration", "-1"], USAGE, "argument --duration: -1 is out of range"),
    (["serve", "--duration", "nan"], USAGE, "argument --duration: nan is not a finite number"),
    (["serve", "--tcp", "70000"], USAGE, "argument --tcp: 70000 is out of range"),
    (["serve", "--eeprom", f"{UNWRITABLE}/e.bin", "--duration", "1"], USAGE, "--eeprom"),
    (["serve", "--plant", "--plant-disturbance", "inf", "1"], USAGE, "argument --plant-disturbance: inf"),
    # tune: the experiment, its [tune] table, outputs, numbers, where it runs
    (["tune", "nowhere.toml"], USAGE, "no experiment 'nowhere.toml'"),
    (["tune", "fig4"], USAGE, "the experiment has no [tune] table"),
    (["tune", "lever_arm_robust", "--plot", "afile"], USAGE, "--plot afile: exists and is not a folder"),
    (["tune", "lever_arm_robust", "--out", "afile/x.json"], USAGE, "--out afile/x.json: afile is a file"),
    (["tune", "lever_arm_robust", "--trials", "0"], USAGE, "argument --trials: 0 is not allowed"),
    (["tune", "lever_arm_robust", "--workers", "2", "--dask", "tcp://127.0.0.1:1"], USAGE, "not allowed with"),
    (["tune", "lever_arm_robust", "--tunable", "sample_time=0.001:0.002"], USAGE, "tune.tunables.sample_time"),
    # dashboard: checked before any board is opened
    (["dashboard", "--port", "sim", "--http", "70000"], USAGE, "argument --http: 70000 is out of range"),
    (["dashboard", "--port", "sim", "--duration", "-1"], USAGE, "argument --duration: -1 is out of range"),
    (["dashboard", "--port", "sim", "--foxglove", "99999"], USAGE, "argument --foxglove: 99999 is out of range"),
    (["dashboard", "--port", "sim", "--record-dir", "afile/x"], USAGE, "--record-dir afile/x: afile is a file"),
    (["dashboard", "--port", "sim", "--record-dir", UNWRITABLE], USAGE, "cannot write into /proc"),
    (["dashboard", "--port", "sim", "--host", "0.0.0.0"], USAGE, "--host '0.0.0.0': give the one address"),
    (["dashboard"], USAGE, "no port: give --port"),
    (["dashboard", "--port", "/dev/ttyKAPPA0"], RUNTIME, "no serial port /dev/ttyKAPPA0"),
    # bench, demo
    (["bench", "--spec", "nowhere.py"], USAGE, "no spec 'nowhere.py'"),
    (["demo", "--out", "afile/x"], USAGE, "--out afile/x: afile is a file, not a folder"),
    (["demo", "--out", UNWRITABLE], USAGE, f"--out {UNWRITABLE}: cannot write into /proc"),
    (["demo", "--duration", "-1"], USAGE, "argument --duration: -1 is out of range"),
    (["demo", "--duration", "nan"], USAGE, "argument --duration: nan is not a finite number"),
]


def _argv(case) -> list[str]:
    return case.values[0] if hasattr(case, "values") else case[0]


def files_under(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def workdir(tmp_path, tmp_path_factory, monkeypatch):
    """A working folder with a regular file `afile`, a small capture `cap.csv` and a junk
    `junk.mcap`; no port in the environment or a config file."""
    from kappa.host.telemetry_log import CaptureWriter

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("KAPPA_PORT", raising=False)
    monkeypatch.delenv("KAPPA_CONFIG", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))   # no config file there
    monkeypatch.setenv("KAPPA_PROGRESS", "0")
    (tmp_path / "afile").write_text("a regular file\n")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    w = CaptureWriter(tmp_path / "cap.csv", ["t_ms", "y", "r", "u", "kappa"], {})
    for i in range(10):
        w.write(i * 0.01, i, {"t_ms": 10.0 * i, "y": 0.0, "r": 1.0, "u": 0.1, "kappa": 1.0}, 0)
    w.close()
    return tmp_path


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse's usage errors leave through SystemExit(2)
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("argv, status, message", CASES, ids=[" ".join(_argv(c))[:70] for c in CASES])
def test_a_bad_command_line_is_one_line_with_the_documented_status(argv, status, message, workdir, capsys):
    before = files_under(workdir)
    code, out, err = run_main(argv, capsys)
    assert code == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err
    assert lines[0].startswith("kappa ") and ": error: " in lines[0]
    assert "Traceback" not in err and out == ""
    assert files_under(workdir) == before   # nothing half-written, no temporary file, no folder made


def test_every_subcommand_has_bad_cases():
    """The table above covers each subcommand `kappa --help` lists (a new one needs rows)."""
    parser = cli.build_parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    covered = {_argv(c)[0] for c in CASES}
    assert commands <= covered, commands - covered


def test_a_folder_given_for_an_output_file_is_refused(workdir, capsys):
    (workdir / "somewhere").mkdir()
    code, _, err = run_main(["sim", "fig4", "--csv", "somewhere"], capsys)
    assert code == USAGE and "--csv somewhere: is a folder; give a file name" in err


def test_no_png_is_left_behind_when_a_later_output_fails(workdir, capsys):
    """The issue's case: fig12 with a good --plot folder and a --csv inside a file. The --csv
    is refused before the run, so no PNG is drawn, and the folder --plot named is not made."""
    code, _, err = run_main(["sim", "fig12", "--plot", "pngs", "--csv", "afile/x.csv"], capsys)
    assert code == USAGE
    assert not (workdir / "pngs").exists() and not list(workdir.glob(".*kappa-tmp*"))


def test_the_exit_statuses_are_documented_in_help():
    out = subprocess.run([sys.executable, "-m", "kappa.host.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for status, meaning in ((1, "a runtime failure"), (2, "a usage error"), (3, "the board raised a fault or rebooted")):
        assert any(line.strip().startswith(f"{status} ") and meaning in line for line in out.stdout.splitlines()), \
            out.stdout
    assert "$KAPPA_PORT" in out.stdout


def test_a_closed_stdout_ends_quietly():
    """`kappa sim --list | head -0`: stdout closed before kappa writes; no BrokenPipe traceback,
    the status a shell gives a process ended by SIGPIPE."""
    proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "sim", "--list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == cli.EXIT_BROKEN_PIPE
    assert err == "", err


def test_exit_status_of_each_error_class():
    """The mapping behind the table, class by class (EXIT_STATUS_HELP)."""
    from kappa.codegen.errors import KappaError, ParameterError, SpecError
    from kappa.host.board import BoardMismatch, BoardRefused, BoardTimeout, UnknownParameter
    from kappa.host.outputs import OutputError
    from kappa.host.transport import TransportError

    assert cli.exit_status(SpecError("x")) == cli.exit_status(ParameterError("x")) == USAGE
    assert cli.exit_status(OutputError("x")) == cli.exit_status(UnknownParameter("x")) == USAGE
    assert cli.exit_status(BoardRefused("x", "out_of_range")) == USAGE
    assert cli.exit_status(BoardRefused("x", "fault")) == cli.EXIT_BOARD_FAULT
    assert cli.exit_status(BoardRefused("x", "armed")) == RUNTIME
    for runtime in (BoardTimeout("x"), BoardMismatch("x"), TransportError("x"), KappaError("x"), OSError(5, "EIO")):
        assert cli.exit_status(runtime) == RUNTIME
    assert cli.error_line(FileNotFoundError(2, "No such file or directory", "a/b")) == "a/b: No such file or directory"
