"""Shared set-up of the tests that run the firmware on the emulated board (mark them `avr`).

Every board here is the real firmware ELF (firmware/Makefile) running in the simavr harness;
nothing fakes the firmware side of the link.
"""

from __future__ import annotations

import json
import math
import shutil
import struct
from pathlib import Path

import pytest

from kappa.codegen import protocol
from kappa.host import firmware
from kappa.host.board import Board, BoardRefused



def build_default() -> firmware.BuildResult:
    return firmware.build()


def manifest_of(result: firmware.BuildResult) -> dict:
    return json.loads((result.generated / "kappa_manifest.json").read_text())


def open_board(result: firmware.BuildResult, **kwargs) -> Board:
    """A started emulated board with the firmware of `result` (kwargs go to open_transport)."""
    return Board.open("sim", manifest=manifest_of(result), elf=result.elf, **kwargs)


def have_clang_fuzzer() -> bool:
    return shutil.which("clang") is not None and any(
        Path("/usr/lib").glob("llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a"))


def f32(x: float) -> float:
    """x rounded to float32, as the board stores it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def check_param_table(board: Board, rows) -> None:
    """PARAM_LIST rows against the manifest (spec tunables) and codegen.protocol (board params)."""
    manifest = board.manifest["parameters"]
    assert [r.id for r in rows] == [p["id"] for p in manifest] + [
        protocol.BOARD_PARAM_BASE + i for i in range(len(protocol.BOARD_PARAMS))]
    for row, p in zip(rows, manifest):
        assert (row.name, row.kind) == (p["name"], p["kind"])
        assert (row.min, row.max, row.default, row.value) == (f32(p["min"]), f32(p["max"]),
                                                             f32(p["default"]), f32(p["default"]))
    for row, p in zip(rows[len(manifest):], protocol.BOARD_PARAMS):
        assert (row.name, row.kind, row.default) == (p.name, p.kind, f32(p.default))


def check_set_refusals(board: Board) -> None:
    """SET answers with the applied value, or refuses with the reason and keeps the old value;
    whatever the link (UART or CAN)."""
    assert board.param_set("prediction_time", 0.15) == pytest.approx(0.15)
    assert board.param_get("prediction_time") == pytest.approx(0.15)
    for value, status in ((5.0, "out_of_range"), (math.nan, "not_finite"), (math.inf, "not_finite")):
        with pytest.raises(BoardRefused, match=status) as err:
            board.param_set("prediction_time", value)
        assert err.value.value == pytest.approx(0.15)             # the value kept
    with pytest.raises(BoardRefused, match="not_whole") as err:
        board.param_set("reference_mode", 1.5)                    # int kind: whole numbers only
    assert err.value.value == 0.0
    with pytest.raises(BoardRefused, match="out_of_range"):
        board.param_set("reference_mode", 3.5)                    # outside [0, 3]: the range first
    assert board.param_set("reference_mode", 2) == 2.0
    with pytest.raises(BoardRefused, match="out_of_range"):
        board.param_set("encoder_ppr", 0)
    with pytest.raises(BoardRefused, match="unknown_param"):
        board.param_set(99, 1.0)
    board.reset_params()
    assert board.param_get("prediction_time") == pytest.approx(0.2)
