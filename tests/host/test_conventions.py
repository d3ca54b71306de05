"""The command line's conventions: outputs whole or not at all, the default port (KAPPA_PORT,
then a config file), progress on slow steps, JSON numbers as numbers, tables that are not cut
in a pipe, units in every parameter answer, one warning for a board on its defaults, a
closed pipe that ends quietly. Board cases run the real firmware on the emulated board."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from kappa.host import config, progress
from kappa.host.commands.common import print_json, print_table, resolve_port
from kappa.host.outputs import OutputError, Outputs


def kappa(*args, env=None):
    return subprocess.run([sys.executable, "-m", "kappa.host.cli", *args], capture_output=True, text=True,
                          env={**os.environ, "KAPPA_PROGRESS": "0", **(env or {})})


# ------------------------------------------------------------------ outputs
def test_outputs_appear_together_at_commit(tmp_path):
    with Outputs() as out:
        a = out.file(tmp_path / "new" / "a.txt", "--a")
        d = out.directory(tmp_path / "plots", "--plot")
        a.write_text("A")
        (d / "p.png").write_bytes(b"png")
        assert not (tmp_path / "new" / "a.txt").exists() and not (tmp_path / "plots").exists()
        assert out.final_path(d / "p.png") == tmp_path / "plots" / "p.png"
    assert (tmp_path / "new" / "a.txt").read_text() == "A" and (tmp_path / "plots" / "p.png").read_bytes() == b"png"
    assert oct((tmp_path / "new" / "a.txt").stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    assert not [p for p in tmp_path.rglob("*") if "kappa-tmp" in p.name]


def test_an_error_before_commit_leaves_nothing(tmp_path):
    (tmp_path / "plots").mkdir()
    (tmp_path / "plots" / "old.png").write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with Outputs() as out:
            (out.directory(tmp_path / "plots", "--plot") / "new.png").write_bytes(b"new")
            out.file(tmp_path / "deep" / "er" / "x.csv", "--csv").write_text("x")
            raise RuntimeError("the run failed")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["old.png", "plots"]   # made folders removed too


def test_an_existing_folder_keeps_its_other_files(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "keep.txt").write_text("k")
    (tmp_path / "r" / "report.md").write_text("old")
    with Outputs() as out:
        (out.directory(tmp_path / "r", "--report") / "report.md").write_text("new")
    assert (tmp_path / "r" / "keep.txt").read_text() == "k" and (tmp_path / "r" / "report.md").read_text() == "new"


@pytest.mark.parametrize("target, kind, message", [
    ("afile/x.csv", "file", "afile is a file, not a folder"),
    ("afile", "dir", "exists and is not a folder"),
    ("adir", "file", "is a folder; give a file name"),
    ("/proc/kappa-x/y.csv", "file", "cannot write into /proc"),
    ("/dev/null", "file", "not a regular file"),
])
def test_a_destination_that_cannot_be_written_is_refused_naming_the_argument(tmp_path, target, kind, message):
    (tmp_path / "afile").write_text("")
    (tmp_path / "adir").mkdir()
    path = target if target.startswith("/") else tmp_path / target
    with pytest.raises(OutputError, match=message) as err:
        with Outputs() as out:
            (out.file if kind == "file" else out.directory)(path, "--out")
    assert str(err.value).startswith(f"--out {path}")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ------------------------------------------------------------------ the default port
def test_the_port_comes_from_the_flag_then_the_environment_then_the_config_file(tmp_path, monkeypatch):
    import argparse

    cfg = tmp_path / "kappa.toml"
    cfg.write_text('port = "socket://127.0.0.1:5999"\nbaud = 1000000\n')
    monkeypatch.setenv("KAPPA_CONFIG", str(cfg))
    monkeypatch.setenv("KAPPA_PORT", "/dev/ttyENV")

    def resolved(port=None, baud=None):
        args = argparse.Namespace(port=port, baud=baud)
        return resolve_port(args), args.baud

    assert resolved("/dev/ttyFLAG") == ("/dev/ttyFLAG", 1000000)     # the flag wins; baud from the file
    assert resolved(baud=9600) == ("/dev/ttyENV", 9600)              # then $KAPPA_PORT
    monkeypatch.delenv("KAPPA_PORT")
    assert resolved() == ("socket://127.0.0.1:5999", 1000000)        # then the config file
    cfg.write_text('port = 5\n')
    with pytest.raises(config.ConfigError, match="port must be a str"):
        resolved()
    cfg.write_text('colour = "red"\n')
    with pytest.raises(config.ConfigError, match="unknown key 'colour'"):
        resolved()
    cfg.write_text('port = "unterminated\n')
    with pytest.raises(config.ConfigError, match="not valid TOML"):
        resolved()
    cfg.unlink()
    with pytest.raises(config.ConfigError, match="which does not exist"):
        resolved()
    monkeypatch.delenv("KAPPA_CONFIG")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg"))
    assert config.config_path() == tmp_path / "xdg" / "kappa" / "config.toml"
    with pytest.raises(Exception, match="no port: give --port"):
        resolved()


# ------------------------------------------------------------------ progress, JSON, tables
def test_a_slow_step_says_so_and_a_quick_one_stays_quiet(monkeypatch, capsys):
    monkeypatch.setenv(progress.ENV, "1")
    monkeypatch.setattr(progress, "AFTER_S", 0.05)
    with progress.step("kappa x", "a quick step"):
        pass
    with progress.step("kappa x", "a slow step"):
        time.sleep(0.5)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "kappa x: a slow step ..." and lines[1].startswith("kappa x: a slow step: done in ")
    assert len(lines) == 2
    monkeypatch.setenv(progress.ENV, "0")
    with progress.step("kappa x", "a slow step, not wanted"):
        time.sleep(0.2)
    assert capsys.readouterr().err == ""


def test_json_keeps_numbers_numbers(capsys):
    import numpy as np

    print_json({"frames": 501, "t": np.float32(0.5), "n": np.int64(3), "bad": float("nan"), "xs": np.arange(2)})
    assert json.loads(capsys.readouterr().out) == {"frames": 501, "t": 0.5, "n": 3, "bad": None, "xs": [0, 1]}


def test_a_table_in_a_pipe_is_plain_and_never_cut(capsys):
    name = "telemetry_decimation_of_a_very_long_name_indeed"
    print_table("board parameters", ["name", "value"], [[name, "5"], ["x", "12345"]], right=("value",))
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["board parameters", "name" + " " * (len(name) - 2) + "value",
                     f"{name}      5", "x" + " " * (len(name) + 1) + "12345"]


@pytest.mark.avr
def test_a_closed_pipe_is_quiet_for_a_board_command_too():
    proc = subprocess.Popen([sys.executable, "-m", "kappa.host.cli", "param", "list", "--json", "--port", "sim"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                       # `| head` that has read enough
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141 and "Traceback" not in err and "BrokenPipe" not in err, err


# ------------------------------------------------------------------ parameters on the board
@pytest.mark.avr
def test_every_json_parameter_answer_carries_its_unit(tmp_path):
    port = ["--port", "sim", "--eeprom", str(tmp_path / "e.bin")]
    got = json.loads(kappa("param", "get", "prediction_time", "--json", *port).stdout)
    assert got == {"name": "prediction_time", "value": pytest.approx(0.2), "unit": "s"}
    put = json.loads(kappa("param", "set", "heartbeat_timeout", "0.5", "--json", *port).stdout)
    assert put["unit"] == "s" and put["applied"] == 0.5 and put["requested"] == 0.5
    rows = json.loads(kappa("param", "list", "--json", *port).stdout)["parameters"]
    assert {r["name"]: r["unit"] for r in rows}["torque_limit"] == "N m"
    assert all("unit" in r for r in rows)
    plain = kappa("param", "list", *port).stdout.splitlines()      # not a terminal: plain, whole names
    assert any(line.split()[1:3] == ["telemetry_decimation", "5"] for line in plain[2:]), plain


@pytest.mark.avr
def test_kappa_port_is_the_default_port(tmp_path):
    out = kappa("param", "get", "observer_eps", "--eeprom", str(tmp_path / "e.bin"),
                env={"KAPPA_PORT": "sim", "KAPPA_CONFIG": "", "XDG_CONFIG_HOME": str(tmp_path)})
    assert out.returncode == 0 and out.stdout.strip() == "observer_eps = 0.02 s", out.stderr


@pytest.mark.avr
@pytest.mark.parametrize("damage, reason", [("crc", "is corrupt (CRC mismatch)"), ("magic", "is not a kappa image")])
def test_a_board_on_its_defaults_says_so_once(tmp_path, damage, reason):
    """An EEPROM image saved by the board, then damaged: the board boots from its defaults and
    every board command says so in one warning line (and still works)."""
    eeprom = tmp_path / "e.bin"
    port = ["--port", "sim", "--eeprom", str(eeprom)]
    assert kappa("param", "set", "prediction_time", "0.3", "--save", *port).returncode == 0
    ok = kappa("param", "get", "prediction_time", *port)
    assert ok.stderr == "" and ok.stdout.strip() == "prediction_time = 0.3 s"     # a good image: no warning
    image = bytearray(eeprom.read_bytes())
    image[0 if damage == "magic" else 12] ^= 0xFF
    eeprom.write_bytes(bytes(image))
    out = kappa("param", "get", "prediction_time", *port)
    assert out.returncode == 0 and out.stdout.strip() == "prediction_time = 0.2 s"   # the default
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith("kappa param: warning: the board booted from its default parameters") and reason in line
    cap = kappa("telemetry", "capture", "--duration", "0.3", "--out", str(tmp_path / "c.csv"), *port)
    assert cap.returncode == 0 and sum("booted from its default parameters" in ln for ln in cap.stderr.splitlines()) == 1
