"""The protocol over CAN: the param and telemetry tests of test_firmware_params.py over
python-can's virtual bus, against the firmware's own C (app, params, control, frame parser,
can_link, MCP2515 driver) built for the host and run by host.can_sim on a model of the MCP2515;
CAN frame loss detected and counted in both directions; the driver's register sequence against
the data sheet; the AVR build with CAN=1; the DBC."""

from __future__ import annotations

import random
import re
import shutil
import struct
import subprocess
import time
import uuid
from pathlib import Path

import pytest

can = pytest.importorskip("can")

from support import REPO
from kappa.codegen import protocol as spec  # noqa: E402
from kappa.host import firmware  # noqa: E402
from kappa.host.board import Board, BoardMismatch, BoardRefused, BoardTimeout, expected_param_hash, load_manifest  # noqa: E402
from kappa.host.can_sim import RESET_WATCHDOG, CanSimBoard, build_library  # noqa: E402
from kappa.host.can_transport import (CHUNK, DBC_PATH, ID_BASE, SEQ_MASK, SOF, ChunkDecoder, ChunkEncoder,  # noqa: E402
                                can_ids, parse_url, render_dbc)
from kappa.host.protocol import Codec, Decoder  # noqa: E402
from kappa.host.transport import TransportError, open_transport  # noqa: E402
from support.firmware import check_param_table, check_set_refusals, f32  # noqa: E402

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc absent")


@pytest.fixture(scope="module")
def manifest():
    return load_manifest()


@pytest.fixture(scope="module")
def library():
    if shutil.which("gcc") is None:
        pytest.skip("gcc absent")
    return build_library()


@pytest.fixture
def rig(library, manifest):
    """A board on a fresh virtual channel, the client's bus opened first (it sees the boot HELLO)."""
    channel = f"kappa-test-{uuid.uuid4().hex[:8]}"
    sim = CanSimBoard(channel, library=library)
    board = Board.open(f"can:virtual:{channel}", manifest=manifest, timeout=2.0)
    sim.start()
    try:
        yield board, sim
    finally:
        board.close()
        sim.stop()
    assert sim.error is None
    assert sim.violations() == (0, "")


def _wait_boot(board: Board, n: int = 1, timeout: float = 2.0):
    deadline = time.monotonic() + timeout
    while len(board.boots()) < n:
        assert time.monotonic() < deadline, "no boot HELLO"
        board.pump(0.02)
    return board.boots()[-1]


# ---------------------------------------------------------------------- the mapping, in Python
def test_url_parsing_and_one_line_errors():
    u = parse_url("can:socketcan:vcan0")
    assert (u.interface, u.channel, u.node, u.ids) == ("socketcan", "vcan0", 1, (0x502, 0x503))
    u = parse_url("can:slcan:/dev/ttyACM0@115200?node=5&bitrate=250000")
    assert (u.channel, u.node, u.bitrate, u.ids) == ("/dev/ttyACM0@115200", 5, 250000, (0x50A, 0x50B))
    assert parse_url("can:sim").interface == "sim"
    for bad, match in (("can:virtual", "can:<interface>:<channel>"), ("can:virtual:x?node=64", "0..63"),
                       ("can:virtual:x?speed=1", "unknown CAN URL option"), ("can:virtual:x?node=a", "bad CAN URL")):
        with pytest.raises(TransportError, match=match) as err:
            open_transport(bad)
        assert "\n" not in str(err.value)
    with pytest.raises(TransportError, match="cannot open can:nosuchinterface:x"):
        open_transport("can:nosuchinterface:x")


def test_chunking_keeps_frames_aligned():
    codec = Codec()
    stream = b"".join(codec.encode("param_set", id=i, value=float(i)) for i in range(3))
    stream += codec.encode("heartbeat")
    enc = ChunkEncoder()
    chunks = enc.encode(stream[:5]) + enc.encode(stream[5:])       # writes split mid-frame
    assert all(2 <= len(c) <= 1 + CHUNK for c in chunks)
    assert [c[0] & SEQ_MASK for c in chunks] == list(range(len(chunks)))
    starts = [bool(c[0] & SOF) for c in chunks]
    assert sum(starts) == 4 and starts[0]                          # one SOF per protocol frame
    for prev, c in zip(chunks, chunks[1:]):
        assert bool(c[0] & SOF) == (prev[-1] == 0)                 # a chunk never runs past 0x00
    dec = ChunkDecoder()
    assert b"".join(dec.feed(c) for c in chunks) == stream
    assert dec.counters() == {"chunks": len(chunks), "lost": 0, "bad": 0, "skipped": 0}


@pytest.mark.parametrize("seed", range(5))
def test_lost_chunks_never_make_a_wrong_frame(seed):
    """Random frames, random CAN frames lost: every decoded frame is one that was sent, and each
    lost frame shows as a sequence gap."""
    rng = random.Random(seed)
    sent = [("param_value", dict(id=rng.randrange(256), status=0, value=rng.uniform(-9, 9))) for _ in range(250)]
    wire = [Codec.encode_raw(spec.message(n).id, i & 0xFF, _payload(n, f), spec.message(n).crc_extra)
            for i, (n, f) in enumerate(sent)]
    chunks = ChunkEncoder().encode(b"".join(wire))
    lost = sorted(rng.sample(range(1, len(chunks) - 1), 25))   # a loss shows at the next frame
    dec, frames = ChunkDecoder(), Decoder("board")
    got = []
    for i, c in enumerate(chunks):
        if i not in lost:
            got += frames.feed(dec.feed(c))
    assert dec.lost == len(lost)
    by_seq = {i & 0xFF: f for i, (_, f) in enumerate(sent)}
    for f in got:
        want = by_seq[f.seq]
        assert f.fields["id"] == want["id"] and f.fields["value"] == pytest.approx(want["value"])
    assert frames.counters["frames"] + frames.counters["seq_gaps"] == len(sent)   # every loss counted
    assert 0 < len(got) < len(sent)


def _payload(name, fields):
    from kappa.host.protocol import encode_payload

    return encode_payload(spec.message(name), fields)


def test_c_constants_match_host(library):
    header = (REPO / "firmware" / "src" / "can_link.h").read_text()
    consts = {m[0]: int(m[1], 0) for m in re.findall(r"#define (CAN_LINK_\w+) (0x[0-9A-Fa-f]+|\d+)u", header)}
    assert (consts["CAN_LINK_ID_BASE"], consts["CAN_LINK_SOF"], consts["CAN_LINK_SEQ_MASK"],
            consts["CAN_LINK_CHUNK"]) == (ID_BASE, SOF, SEQ_MASK, CHUNK)
    c = CanSimBoard(library=library).load().constants()
    assert (c["host_to_board_id"], c["board_to_host_id"], c["node"]) == (*can_ids(1), 1)


def test_dbc_is_current_and_decodes():
    import cantools

    assert DBC_PATH.read_text() == render_dbc(), "regenerate: python -m kappa.host.can_transport"
    db = cantools.database.load_file(str(DBC_PATH))
    msg = db.get_message_by_frame_id(can_ids(1)[1])
    assert msg.decode(bytes([SOF | 5, 1, 2, 3, 4, 5, 6, 0])) == {
        "seq": 5, "sof": 1, "byte1": 1, "byte2": 2, "byte3": 3, "byte4": 4, "byte5": 5, "byte6": 6, "byte7": 0}


# ---------------------------------------------------------------------- the MCP2515 driver
def _bit_timing(cnf1, cnf2, cnf3, osc):
    brp, sjw = cnf1 & 0x3F, (cnf1 >> 6) + 1
    assert cnf2 & 0x80, "BTLMODE: PS2 must come from CNF3"
    prop, ps1, ps2 = (cnf2 & 7) + 1, ((cnf2 >> 3) & 7) + 1, (cnf3 & 7) + 1
    tq = 1 + prop + ps1 + ps2
    # data sheet 5.3: PS2 >= 2 TQ (IPT), PROP + PS1 >= PS2, SJW <= PS2, 8..25 TQ a bit
    assert ps2 >= 2 and prop + ps1 >= ps2 and sjw <= ps2 and 8 <= tq <= 25
    return osc / (2 * (brp + 1) * tq), (1 + prop + ps1) / tq


@needs_gcc
@pytest.mark.parametrize("osc_hz", [16_000_000, 8_000_000])
def test_driver_register_sequence_follows_the_datasheet(osc_hz):
    lib = build_library(osc_hz=osc_hz)
    sim = CanSimBoard(library=lib, osc_hz=osc_hz).load()
    assert sim.boot_status == 0                              # MCP2515_OK
    log = [mosi for mosi, _ in sim.spi_log()]
    miso = {i: m for i, (_, m) in enumerate(sim.spi_log())}
    assert log[0] == b"\xc0"                                 # RESET first
    i = 1
    while log[i][:2] == b"\x03\x0e":                         # CANSTAT until configuration mode
        i += 1
    assert miso[i - 1][2] & 0xE0 == 0x80
    assert log[i][:2] == b"\x03\x0f" and miso[i][2] == 0x87  # CANCTRL at its reset value: a chip
    writes = {}
    order = []
    for mosi in log[i + 1:]:
        if mosi[0] == 0x02:
            writes[mosi[1]] = mosi[2:]
            order.append(mosi[1])
        if mosi == b"\x02\x0f\x00":
            break
    cnf3, cnf2, cnf1, caninte = writes[0x28]
    bitrate, sample = _bit_timing(cnf1, cnf2, cnf3, osc_hz)
    assert bitrate == 500_000 and 0.75 <= sample <= 0.875
    assert caninte == 0x23                                  # RX0IE | RX1IE | ERRIE
    mask = bytes([0xFF, 0xE0, 0, 0])
    assert writes[0x20] == mask * 2                          # RXM0, RXM1: all 11 bits
    fid = bytes([0x502 >> 3, (0x502 & 7) << 5, 0, 0])
    assert writes[0x00] == fid * 3 and writes[0x10] == fid * 3   # RXF0..5: our id, standard only
    assert writes[0x60] == b"\x04" and writes[0x70] == b"\x00"   # roll-over, filters on
    assert order[-1] == 0x0F and writes[0x0F] == b"\x00"     # normal mode requested last ...
    k = log.index(b"\x02\x0f\x00") + 1
    while log[k][:2] == b"\x03\x0e" and miso[k][2] & 0xE0:
        k += 1
    assert log[k][:2] == b"\x03\x0e" and miso[k][2] & 0xE0 == 0   # ... and confirmed in CANSTAT
    assert not any(t[0] in (0x40, 0x81) for t in log[:k])    # before any transmission
    assert (sim.register(0x2A), sim.register(0x29), sim.register(0x28)) == (cnf1, cnf2, cnf3)
    assert sim.violations() == (0, "")                       # config-only writes in config mode


def test_the_model_flags_a_driver_that_breaks_the_datasheet(library):
    """The checks are not vacuous: CNF1 written in normal mode is refused and flagged."""
    sim = CanSimBoard(library=library).load()
    lib = sim.lib
    cnf1 = sim.register(0x2A)
    lib.hal_spi_select()
    for b in (0x02, 0x2A, 0x3F):                             # WRITE CNF1 = 0x3F
        lib.hal_spi_transfer(b)
    lib.hal_spi_deselect()
    n, msg = sim.violations()
    assert n == 1 and "configuration-only register" in msg and "0x2A" in msg
    assert sim.register(0x2A) == cnf1                        # ignored, as the chip does


def test_other_ids_are_filtered_by_the_chip(rig):
    board, sim = rig
    _wait_boot(board)
    before = sim.link_stats()["rx_chunks"]
    bus = board.transport.bus
    for arb, ext in ((can_ids(1)[1], False), (can_ids(2)[0], False), (can_ids(1)[0], True), (0x000, False)):
        bus.send(can.Message(arbitration_id=arb, is_extended_id=ext, data=b"\x80\x01\x02"))
    assert board.hello().spec_name == "lever_arm"           # still talking
    assert sim.delivered["filtered"] >= 4
    assert sim.link_stats()["rx_chunks"] == before + 1       # only the HELLO_REQUEST got in


# ---------------------------------------------------------------------- params over CAN
def test_hello_spec_hash_and_refusal_of_another_spec(rig):
    board, sim = rig
    boot = _wait_boot(board)
    assert boot.eeprom == "blank" and boot.eeprom_defaults
    h = board.check()
    assert h.protocol_hash == spec.PROTOCOL_HASH and h.spec_hash == board.manifest["spec"]["hash32"]
    assert h.param_hash == expected_param_hash(board.manifest)
    other = {**board.manifest, "spec": {**board.manifest["spec"], "name": "damped_pendulum",
                                        "hash32": board.manifest["spec"]["hash32"] ^ 1}}
    with pytest.raises(BoardMismatch, match=r"board runs spec 'lever_arm' \(hash 0x[0-9A-F]{8}\), not 'damped_pendulum'"):
        board.check(other)


def test_param_table_matches_manifest_and_protocol(rig):
    board, _ = rig
    check_param_table(board, board.param_list())


def test_set_answers_applied_value_or_error_and_kept_value(rig):
    board, _ = rig
    check_set_refusals(board)


def test_save_reset_load_and_reboot(rig):
    board, sim = rig
    _wait_boot(board)
    board.param_set("observer_eps", 0.05)
    board.param_set("motor_resistance", 3.5)
    board.save()
    board.reset_params()
    assert board.param_get("observer_eps") == pytest.approx(f32(board.manifest["parameters"][1]["default"]))
    board.load()
    assert board.param_get("observer_eps") == pytest.approx(0.05)
    image = sim.eeprom
    magic, version, count, spec_hash = struct.unpack_from("<HBBI", image)
    assert (magic, version, count) == (0x4B50, 1, len(board.manifest["parameters"]) + len(spec.BOARD_PARAMS))
    assert spec_hash == board.manifest["spec"]["hash32"]
    sim.reboot()                                                 # power cycle: EEPROM kept
    boot = _wait_boot(board, 2)
    assert boot.eeprom == "loaded" and not boot.eeprom_defaults
    assert board.param_get("observer_eps") == pytest.approx(0.05)
    assert board.param_get("motor_resistance") == pytest.approx(3.5)


def test_can_sim_url_keeps_eeprom_in_a_file(manifest, library, tmp_path):
    ee = tmp_path / "eeprom.bin"
    with Board.open("can:sim", manifest=manifest, eeprom=ee) as b:
        assert b.check().eeprom == "blank"
        b.param_set("prediction_time", 0.3)
        b.save()
    assert ee.read_bytes()[:2] == b"\x50\x4b"
    with Board.open("can:sim", manifest=manifest, eeprom=ee) as b:
        assert b.hello().eeprom == "loaded"
        assert b.param_get("prediction_time") == pytest.approx(0.3)


def test_save_refused_while_armed_and_armed_telemetry(rig):
    board, _ = rig
    board.param_set("heartbeat_timeout", 5.0)
    board.arm()
    for command in (board.save, board.load, board.reset_params):
        with pytest.raises(BoardRefused, match="armed"):
            command()
    rows = board.telemetry(count=20, keepalive=True, fresh=True)
    assert all(r["state"] & spec.STATE.value("armed") for r in rows)
    board.disarm()
    board.save()


# ---------------------------------------------------------------------- telemetry over CAN
def _steps(rows):
    return [b["t_ms"] - a["t_ms"] for a, b in zip(rows, rows[1:])]


def test_telemetry_stream_has_no_gaps(rig):
    board, sim = rig
    assert board.param_get("telemetry_decimation") == 5            # 500 Hz / 5: 100 Hz
    rows = board.telemetry(count=150, fresh=True)
    period_ms = 5 * round(sim._period * 1e3)
    assert _steps(rows) == [period_ms] * (len(rows) - 1)
    assert board.decoder.counters["seq_gaps"] == 0 and board.decoder.bad_frames == 0
    assert board.transport.link_counters()["lost"] == 0
    c = board.counters()
    assert c["uart_errors"] == 0 and c["tx_dropped"] == 0


@pytest.mark.parametrize("sof", [False, True], ids=["mid-frame", "frame-start"])
def test_lost_can_frame_to_host_is_detected_and_counted(rig, sof):
    board, sim = rig
    board.telemetry(count=5, fresh=True)
    gaps0, bad0 = board.decoder.counters["seq_gaps"], board.decoder.bad_frames
    sim.drop("to_host", count=1, skip=20, sof=sof)
    rows = board.telemetry(count=60)
    assert sim.drops_pending() == 0 and sim.dropped["to_host"] == 1
    assert board.transport.link_counters()["lost"] == 1
    assert board.decoder.counters["seq_gaps"] - gaps0 == 1          # the one frame lost ...
    assert board.decoder.bad_frames - bad0 == (0 if sof else 1)     # ... (its head: cut off, counted)
    steps = _steps(rows)
    assert sorted(set(steps)) == [10, 20] and steps.count(20) == 1  # ... and nothing else


def test_lost_can_frame_to_board_is_counted_and_not_applied(rig):
    board, sim = rig
    board.param_set("prediction_time", 0.15)
    c0 = board.counters()
    sim.drop("to_board", count=1, sof=False)                       # the tail of the next request
    board.send("param_set", id=0, value=0.5)
    with pytest.raises(BoardTimeout):
        board.wait("param_value", timeout=0.3)
    c = board.counters()
    assert c["uart_errors"] - c0["uart_errors"] == 1                # CAN link errors: 1 lost
    bad = sum(c[k] - c0[k] for k in spec.BAD_FRAME_COUNTERS)
    assert bad == 1 and c["rx_seq_gaps"] - c0["rx_seq_gaps"] == 1
    assert board.param_get("prediction_time") == pytest.approx(0.15)   # never applied
    assert sim.link_stats()["rx_lost"] == 1


def test_chip_receive_overflow_is_counted(rig):
    """A board too busy to read the MCP2515: its two receive buffers fill, later frames are lost
    (EFLG RXnOVR); the request they carried is not applied, the one before it is."""
    board, sim = rig
    board.param_set("prediction_time", 0.15)
    board.discard()
    sim.hold(True)
    board.send("param_set", id=0, value=0.25)                      # 2 CAN frames: kept by the chip
    board.send("param_set", id=0, value=0.5)                       # 2 more: lost
    time.sleep(0.05)
    sim.hold(False)
    assert board.wait("param_value")["value"] == pytest.approx(0.25)
    assert board.param_get("prediction_time") == pytest.approx(0.25)
    stats = sim.link_stats()
    assert sim.delivered["overflow"] == 2 and stats["chip_overflows"] >= 1 and stats["rx_lost"] == 2
    assert board.counters()["uart_errors"] == 2


def test_no_listener_does_not_hang_the_board(rig):
    board, sim = rig
    board.telemetry(count=3, fresh=True)
    sim.set_ack(False)                                             # nobody acknowledges
    time.sleep(0.3)
    assert sim.link_stats()["tx_aborted"] >= 1
    sim.set_ack(True)
    assert board.hello().spec_name == "lever_arm"                 # back, no reboot
    assert sim.boots == 1
    assert board.transport.link_counters()["lost"] >= 1


def test_watchdog_reset_after_debug_hang(rig):
    board, sim = rig
    _wait_boot(board)
    assert board.debug("hang") == "ok"
    boot = _wait_boot(board, 2)
    assert boot.watchdog_reset and boot.reset_cause & RESET_WATCHDOG and "watchdog_reset" in boot.state_names
    assert board.hello().spec_name == "lever_arm"


# ---------------------------------------------------------------------- AVR builds
def _avr_make(tmp_path, *args):
    if shutil.which("avr-gcc") is None:
        pytest.skip("avr-gcc absent")
    proc = subprocess.run(["make", "-C", str(REPO / "firmware"), f"BUILD={tmp_path}", *args],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "warning:" not in (proc.stdout + proc.stderr).lower(), proc.stderr
    return tmp_path / "kappa.elf"


def _symbols(elf):
    return subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout


@pytest.mark.avr
@pytest.mark.parametrize("args", [("CAN=1",), ("CAN=1", "CAN_OSC=8000000", "CAN_NODE=7")])
def test_avr_can_build_is_warning_free(tmp_path, args):
    elf = _avr_make(tmp_path, *args)
    flash, sram = firmware.sizes(elf)
    assert flash <= 32 * 1024 - 512 and sram <= 1024             # the UNO minus its bootloader
    syms = _symbols(elf)
    assert "can_link_on_interrupt" in syms and " T __vector_5" in syms   # the INT pin: PCINT2


@pytest.mark.avr
def test_default_avr_build_has_no_can_code(tmp_path):
    syms = _symbols(_avr_make(tmp_path))
    assert not re.search(r"mcp2515|can_link|hal_spi", syms)


# ---------------------------------------------------------------------- the CLI over CAN
def test_kappa_param_over_can_sim(library, manifest, capsys):
    import json

    from kappa.host.cli import main

    default = next(p["default"] for p in manifest["parameters"] if p["name"] == "torque_limit")

    assert main(["param", "set", "observer_eps", "0.05", "--json", "--port", "can:sim"]) == 0
    assert json.loads(capsys.readouterr().out)["applied"] == pytest.approx(0.05)
    assert main(["param", "get", "torque_limit", "--json", "--port", "can:sim"]) == 0
    assert json.loads(capsys.readouterr().out)["value"] == pytest.approx(f32(default))
    assert main(["param", "set", "observer_eps", "9", "--port", "can:sim"]) != 0
    err = capsys.readouterr().err.strip()
    assert "out_of_range" in err and "\n" not in err
