"""Parameters on the real firmware: the table matches the manifest and codegen.protocol, SET
answers with the value applied (or the error and the value kept), and the EEPROM image
(magic, version, spec hash, CRC) survives reboots, is refused while armed, and falls back to
the defaults when corrupt, with HELLO saying so."""

from __future__ import annotations

import binascii
import struct

import pytest

from codegen import protocol as spec
from host.board import BoardMismatch, BoardRefused, expected_param_hash
from fw_support import build_default, check_param_table, check_set_refusals, needs_avr, open_board

pytestmark = needs_avr

IMAGE_VALUES = 8   # magic u16, version u8, count u8, spec hash u32


@pytest.fixture(scope="module")
def fw():
    return build_default()


def test_param_table_matches_manifest_and_protocol(fw):
    with open_board(fw) as b:
        h = b.check()
        assert h.param_hash == expected_param_hash(b.manifest)
        check_param_table(b, b.param_list())


def test_set_answers_applied_value_or_error_and_kept_value(fw):
    with open_board(fw) as b:
        check_set_refusals(b)


def test_board_for_another_spec_is_refused_with_its_name(fw):
    with open_board(fw) as b:
        other = dict(b.manifest)
        other["spec"] = {**b.manifest["spec"], "name": "damped_pendulum", "hash32": b.manifest["spec"]["hash32"] ^ 1}
        with pytest.raises(BoardMismatch, match=r"board runs spec 'lever_arm' \(hash 0x[0-9A-F]{8}\), not 'damped_pendulum'"):
            b.check(other)


def test_board_with_another_telemetry_layout_is_refused(fw):
    """HELLO carries the CRC-16 of the telemetry layout the firmware was generated with: a
    manifest whose record differs only in one field's scale (the ESO's third state sent as eta
    before generator 0.2, as eta / b since) does not match the board."""
    from codegen.manifest import telemetry_hash

    with open_board(fw) as b:
        h = b.check()
        assert h.telemetry_hash == telemetry_hash(b.manifest["telemetry"]) == b.manifest["telemetry_hash"]
        old = [dict(f, scale=1.0) if f["name"] == "xh3" else f for f in b.manifest["telemetry"]]
        with pytest.raises(BoardMismatch, match=r"telemetry layout \(hash 0x[0-9A-F]{4}\) differs"):
            b.check({**b.manifest, "telemetry": old})


def test_save_survives_reboot(fw, tmp_path):
    ee = tmp_path / "eeprom.bin"
    with open_board(fw, eeprom=ee) as b:
        assert b.hello().eeprom == "blank" and b.hello().eeprom_defaults
        b.param_set("observer_eps", 0.05)
        b.param_set("motor_resistance", 3.5)
        b.save()
    with open_board(fw, eeprom=ee) as b:
        h = b.hello()
        assert h.eeprom == "loaded" and not h.eeprom_defaults
        assert b.param_get("observer_eps") == pytest.approx(0.05)
        assert b.param_get("motor_resistance") == pytest.approx(3.5)
        b.param_set("observer_eps", 0.03)
        b.load()                                           # back to the saved image
        assert b.param_get("observer_eps") == pytest.approx(0.05)
    image = ee.read_bytes()
    magic, version, count, spec_hash = struct.unpack_from("<HBBI", image)
    assert (magic, version, count) == (0x4B50, 1, len(b.manifest["parameters"]) + len(spec.BOARD_PARAMS))
    assert spec_hash == b.manifest["spec"]["hash32"]


def test_save_refused_while_armed(fw, tmp_path):
    ee = tmp_path / "eeprom.bin"
    with open_board(fw, eeprom=ee, realtime=True) as b:
        b.param_set("heartbeat_timeout", 5.0)     # stays armed while we talk
        b.arm()
        for command in (b.save, b.load, b.reset_params):
            with pytest.raises(BoardRefused, match="armed"):
                command()
        with pytest.raises(BoardRefused, match="armed"):
            b.param_set("sample_time", 0.004)
        b.disarm()
        b.save()
    assert ee.read_bytes()[:2] == b"\x50\x4b"


@pytest.mark.parametrize("damage, status", [
    ("crc", "bad_crc"), ("magic", "bad_magic"), ("version", "bad_version"), ("spec", "other_spec"),
    ("value", "bad_value"),
])
def test_corrupt_eeprom_boots_defaults_and_hello_says_so(fw, tmp_path, damage, status):
    ee = tmp_path / "eeprom.bin"
    with open_board(fw, eeprom=ee) as b:
        b.param_set("prediction_time", 0.3)
        b.save()
    image = bytearray(ee.read_bytes())
    count = image[3]
    crc_at = IMAGE_VALUES + 4 * count
    if damage == "crc":
        image[IMAGE_VALUES] ^= 0x40                      # a value bit: the CRC no longer matches
    elif damage == "magic":
        image[0] ^= 0xFF
    elif damage == "version":
        image[2] = 7
    elif damage in ("spec", "value"):
        if damage == "spec":
            image[4] ^= 0x01
        else:
            image[IMAGE_VALUES:IMAGE_VALUES + 4] = struct.pack("<f", 99.0)   # h = 99 s: out of range
        image[crc_at:crc_at + 2] = struct.pack("<H", binascii.crc_hqx(bytes(image[:crc_at]), 0))
    ee.write_bytes(bytes(image))
    with open_board(fw, eeprom=ee) as b:
        h = b.hello()
        assert h.eeprom == status
        assert h.eeprom_defaults and "eeprom_defaults" in h.state_names and not h.armed
        assert b.param_get("prediction_time") == pytest.approx(0.2)     # the default
