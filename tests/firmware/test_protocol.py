"""The serial protocol: one description (codegen/protocol.py) -> C header, docs, host codec;
the real firmware on the emulated board decodes what the host encodes, and counts every bad
frame (random bytes included) in exactly one counter."""

from __future__ import annotations

import binascii
import random
import struct
import time

import pytest
from hypothesis import given, settings, strategies as st

from kappa.codegen import protocol as spec
from kappa.host.protocol import BAD_FRAME_COUNTERS, Codec, Decoder, classify_body, encode_payload
from support.firmware import build_default, open_board


# ----------------------------------------------------------------------------- description
def test_generated_header_and_doc_are_up_to_date():
    assert spec.HEADER_PATH.read_text() == spec.render_header(), "run python -m kappa.codegen.protocol"
    assert spec.DOC_PATH.read_text() == spec.render_doc(), "run python -m kappa.codegen.protocol"


def test_header_carries_every_message_once():
    header = spec.HEADER_PATH.read_text()
    for m in spec.MESSAGES:
        assert header.count(f"#define KAPPA_MSG_{m.macro} 0x{m.id:02X}\n") == 1
        assert f"#define KAPPA_MSG_{m.macro}_CRC_EXTRA 0x{m.crc_extra:02X}" in header
    assert f"#define KAPPA_PROTOCOL_HASH    0x{spec.PROTOCOL_HASH:08X}UL" in header


def test_crc_is_xmodem_as_avr_libc():
    # CRC-16/XMODEM check value (the catalogue's "123456789" -> 0x31C3), as _crc_xmodem_update
    assert binascii.crc_hqx(b"123456789", 0) == 0x31C3


def test_portable_crc_in_c_equals_crc_hqx(tmp_path):
    """firmware/src/crc16.h off the AVR (the fuzzer's build) is binascii.crc_hqx(data, 0)."""
    import subprocess

    rng = random.Random(7)
    blobs = [b"123456789", b"", bytes(range(256))] + [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
                                                     for _ in range(20)]
    c = tmp_path / "crc.c"
    c.write_text('#include <stdio.h>\n#include "crc16.h"\nint main(void) { int c, n = 0; uint8_t b[300];'
                 ' while ((c = getchar()) != EOF) b[n++] = (uint8_t)c; printf("%u", crc16_block(0, b, (uint8_t)n));'
                 ' return 0; }\n')
    exe = tmp_path / "crc"
    src = spec.HEADER_PATH.parent
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", f"-I{src}", str(c), "-o", str(exe)], check=True)
    for blob in blobs:
        blob = blob[:255]
        out = subprocess.run([str(exe)], input=blob, capture_output=True, check=True).stdout
        assert int(out) == binascii.crc_hqx(blob, 0)


def test_crc_extra_changes_with_layout():
    a = spec.Message("x", 1, "host", "", (spec.Field("a", "u8"),))
    b = spec.Message("x", 1, "host", "", (spec.Field("a", "u16"),))
    assert a.crc_extra != b.crc_extra


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([m for m in spec.MESSAGES if m.fields]), st.data())
def test_codec_round_trip(msg, data):
    fields = {}
    for f in msg.fixed_fields:
        kind = f.type
        if kind == "f32":
            draw = st.floats(width=32, allow_nan=False)
        else:
            bits = int(kind[1:])
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if kind[0] == "i" else (0, (1 << bits) - 1)
            draw = st.integers(lo, hi)
        if f.count > 1 and kind == "u8":
            fields[f.name] = data.draw(st.binary(min_size=f.count, max_size=f.count))
        elif f.count > 1:
            fields[f.name] = data.draw(st.lists(draw, min_size=f.count, max_size=f.count))
        else:
            fields[f.name] = data.draw(draw)
    if msg.variable_field is not None:
        fields[msg.variable_field.name] = data.draw(st.binary(max_size=msg.variable_field.size))
    wire = Codec().encode(msg.name, **fields)
    assert wire.count(0) == 1 and wire.endswith(b"\x00")
    (frame,) = Decoder(accept=msg.sender).feed(wire)
    assert frame.name == msg.name
    for k, v in fields.items():
        got = frame.fields[k]
        if isinstance(v, float):
            assert got == struct.unpack("<f", struct.pack("<f", v))[0]
        elif isinstance(v, list) and v and isinstance(v[0], float):
            assert got == [struct.unpack("<f", struct.pack("<f", x))[0] for x in v]
        else:
            assert got == v


def test_decoder_counts_each_bad_frame_once():
    c = Codec()
    good = c.encode("param_get", id=1)
    body = good[:-1]
    bad_crc = Codec.encode_raw(0x03, 0, b"\x01", spec.message("param_get").crc_extra ^ 1)
    bad_len = Codec.encode_raw(0x03, 0, b"\x01\x02", spec.message("param_get").crc_extra)
    unknown = Codec.encode_raw(0x7E, 0, b"", 0)
    stream = (good + b"\x05\x01\x00" + bad_crc + bad_len + unknown + b"\x02\x01\x00"
              + bytes(range(1, 100)) + b"\x00" + b"\x00\x00" + body + b"\x00")
    d = Decoder(accept="host")
    frames = d.feed(stream)
    assert [f.name for f in frames] == ["param_get", "param_get"]
    assert d.counters == {"frames": 2, "bad_cobs": 1, "too_short": 1, "too_long": 1, "unknown": 1,
                          "bad_crc": 1, "bad_length": 1, "seq_gaps": 255}


def test_every_refusal_has_its_words():
    """The host prints the board's reason from the one description: a fraction for an int
    parameter is its own status with its own words, not out_of_range."""
    from kappa.host.protocol import status_reason

    assert status_reason("not_whole") == status_reason(spec.STATUS.value("not_whole"))
    assert status_reason("not_whole").startswith("must be a whole number")
    assert "lowered" in status_reason("armed_raise") and "disarm first" in status_reason("armed")
    assert len({status_reason(c.name) for c in spec.STATUS.codes}) == len(spec.STATUS.codes)
    assert status_reason(200) == "status status_200"


def test_encode_refuses_wrong_fields():
    from kappa.host.protocol import ProtocolError

    with pytest.raises(ProtocolError, match="missing fields"):
        encode_payload(spec.message("param_set"), {"id": 1})
    with pytest.raises(ProtocolError, match="unknown fields"):
        encode_payload(spec.message("param_get"), {"id": 1, "x": 2})


# ----------------------------------------------------------------------------- on the board
@pytest.fixture(scope="module")
def fw():
    return build_default()


@pytest.mark.avr
def test_board_answers_every_request(fw):
    with open_board(fw) as b:
        h = b.hello()
        assert h.protocol_hash == spec.PROTOCOL_HASH
        assert h.param_count == len(b.manifest["parameters"]) + len(spec.BOARD_PARAMS)
        assert b.param_get("observer_eps") == pytest.approx(0.02)
        b.reset_params()
        b.send("heartbeat")
        b.reference(0.1, 0.0, 0.0)
        res = b.pil_step(0.0, 0.0, 0.0, 0.0, 0.0, reset=True)
        assert res["u"] == 0.0 and res["cycles"] > 1000
        c = b.counters()
        assert c["rx_frames"] == 7 and c["rx_seq_gaps"] == 0
        assert all(c[f"rx_{n}"] == 0 for n in BAD_FRAME_COUNTERS)
        assert b.decoder.bad_frames == 0 and b.decoder.counters["seq_gaps"] == 0


@pytest.mark.avr
def test_board_counts_malformed_frames_by_kind(fw):
    get = spec.message("param_get")
    frames = {
        "bad_crc": Codec.encode_raw(get.id, 0, b"\x01", get.crc_extra ^ 0x5A),
        "bad_length": Codec.encode_raw(get.id, 0, b"\x01\x02", get.crc_extra),
        "unknown": Codec.encode_raw(0x81, 0, b"", spec.message("hello").crc_extra),  # a board message
        "too_short": b"\x02\x01\x01\x00",
        "bad_cobs": b"\x05\x01\x02\x00",
        "too_long": bytes([0x11] * 80) + b"\x00",
    }
    with open_board(fw) as b:
        b.hello()
        for wire in frames.values():
            b.write(wire)
        c = b.counters()
        for name in BAD_FRAME_COUNTERS:
            assert c[f"rx_{name}"] == 1, name
        assert c["rx_frames"] == 2


@pytest.mark.avr
def test_board_counts_sequence_gaps(fw):
    with open_board(fw) as b:
        b.hello()
        b.codec.seq += 5          # five frames "lost" on the way
        b.hello()
        assert b.counters()["rx_seq_gaps"] == 5


@pytest.mark.avr
def test_random_bytes_never_crash_the_board_and_every_bad_frame_is_counted(fw):
    rng = random.Random(20240605)
    chunks, expected = [], {name: 0 for name in BAD_FRAME_COUNTERS}
    while len(chunks) < 400:
        n = rng.choice([0, 1, 2, 3, 5, 8, 13, 21, 30, 40, 64, 65, 66, 90, 200])
        chunk = bytes(rng.randrange(1, 256) for _ in range(n))
        verdict, _ = classify_body(chunk, accept="host")
        if verdict == "ok":
            continue              # a valid frame by chance would be dispatched: skip it
        if n:
            expected[verdict] += 1
        chunks.append(chunk)
    # and well-formed COBS with damaged contents: random ids, lengths, CRCs, flipped bits
    host_ids = [m.id for m in spec.MESSAGES if m.sender == "host"]
    while len(chunks) < 700:
        msg_id = rng.choice(host_ids + [0x00, 0x40, 0x85, 0xFF])
        payload = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 30)))
        msg = spec.message_by_id(msg_id)
        extra = msg.crc_extra if msg is not None and rng.random() < 0.5 else rng.randrange(256)
        wire = bytearray(Codec.encode_raw(msg_id, rng.randrange(256), payload, extra))[:-1]
        if rng.random() < 0.3:
            wire[rng.randrange(len(wire))] = rng.randrange(1, 256)
        verdict, _ = classify_body(bytes(wire), accept="host")
        if verdict == "ok":
            continue
        expected[verdict] += 1
        chunks.append(bytes(wire))
    rng.shuffle(chunks)
    blob = b"\x00".join(chunks) + b"\x00"
    # also raw noise with its own zeros, classified the same way
    noise = bytes(rng.randrange(0, 256) for _ in range(3000)) + b"\x00"
    for part in noise.split(b"\x00")[:-1]:
        verdict, _ = classify_body(part, accept="host")
        assert verdict != "ok"
        if part:
            expected[verdict] += 1
    with open_board(fw) as b:
        emulated = b.transport.board
        before = b.hello()
        boots = len(b.boots())
        uptime = b.counters()["uptime_ms"]
        t0 = time.monotonic()
        for i in range(0, len(blob), 512):
            b.write(blob[i:i + 512])
        b.write(noise)
        c = b.counters()
        got = {name: c[f"rx_{name}"] for name in BAD_FRAME_COUNTERS}
        assert got == expected
        assert c["uart_errors"] == 0 and c["rx_frames"] == 3
        assert c["uptime_ms"] > uptime
        after = b.hello()
        assert len(b.boots()) == boots, "the board rebooted (an unsolicited boot HELLO)"
        assert after.reset_cause == before.reset_cause
        assert emulated.alive
        assert time.monotonic() - t0 < 60
    assert emulated.result.state == "stopped"     # stopped by us, never "crashed"
    assert all(expected.values()), expected       # every kind of bad frame occurred


@pytest.mark.avr
def test_a_burst_of_requests_gets_the_newest_answer_and_counts_the_one_dropped(fw):
    """Four HELLO requests back to back (6 bytes, 0.56 ms each on the line), no telemetry: the
    first two answers (58 bytes each, 5.4 ms on the line) fit the 127-byte transmit ring at once,
    the third is held, the fourth arrives before the ring has room and replaces it. The board
    never waits: answers 1, 2 and 4 leave in order, and COUNTERS counts the third."""
    with open_board(fw) as b:
        b.param_set("telemetry_decimation", 0)
        b.discard()
        dropped0 = b.counters()["tx_replies_dropped"]
        seqs = [(b.codec.seq + i) & 0xFF for i in range(4)]
        b.write(b"".join(b.codec.encode("hello_request") for _ in range(4)))
        answers = [b.wait("hello", lambda f: f["request_seq"] in seqs)["request_seq"] for _ in range(3)]
        assert answers == [seqs[0], seqs[1], seqs[3]]
        assert b.counters()["tx_replies_dropped"] - dropped0 == 1
        assert b.decoder.counters["seq_gaps"] == 0        # nothing the board sent was lost


def test_make_fuzz_runs_ten_million_inputs_and_make_test_does_not():
    """`make fuzz` (the top-level Makefile) runs the libFuzzer target on the frame parser for
    10^7 inputs; `make test` leaves it to tests/firmware/test_build.py's 10^6."""
    import subprocess

    from support import REPO

    fuzz = subprocess.run(["make", "-n", "-C", str(REPO), "fuzz"], capture_output=True, text=True, check=True).stdout
    assert "fuzz_frame -runs=10000000 " in fuzz and "-artifact_prefix=" in fuzz
    test = subprocess.run(["make", "-n", "-C", str(REPO), "test"], capture_output=True, text=True, check=True).stdout
    assert "fuzz" not in test
