"""The host-side AVR executor (codegen.fixed.avr_exec), opcode by opcode.

Every case is worked by hand from the AVR Instruction Set Manual's definition of the opcode
(result, and each of the flags C Z N V S H it defines), not from the executor; `flags` lists
the flags set after the instruction (the others clear). Cycle counts are the ATmega328P's
(datasheet, instruction set summary). Whether the executor agrees with simavr is
tests/fixed/test_avr_variants_simavr.py; whether the steps it runs equal the integer model is
tests/fixed/test_avr_variants.py.
"""

import numpy as np
import pytest

from kappa.codegen.fixed.avr_exec import RAMEND, ExecError, Machine, Program
from kappa.codegen.fixed.avr_ir import Directive, Ins, parse
from kappa.codegen.fixed.primitives import M8X16_SEQUENCE, M16_SEQUENCE, MUS_SEQUENCE, render_sequence

ALL = "CZNVSH"


def execute(lines, regs=None, flags="", n=1, flash=None):
    """Run lines (then RET) as function f on n machines: registers and flags set first."""
    items = [Directive("f:")] + parse(lines) + [Ins("ret")]
    m = Machine(n)
    for r, v in (regs or {}).items():
        m.r[r] = np.asarray(v) & 0xFF
    for f in flags:
        m.sreg["CZNVSHTI".index(f)] = True
    for name, (address, data) in (flash or {}).items():
        m.load_flash(name, address, data)
    cycles = m.call(items, "f", call_cycles=0)
    return m, cycles


def set_flags(m, case=0) -> str:
    return "".join(f for f in ALL if m.sreg["CZNVSHTI".index(f), case])


def word(m, lo: int) -> int:
    """The 16-bit value in registers lo (low byte) and lo + 1 of machine 0."""
    return int(m.r[lo, 0]) | int(m.r[lo + 1, 0]) << 8


def same(a: str, b: str) -> bool:
    return sorted(a) == sorted(b)


@pytest.mark.parametrize("op, d, r, c_in, result, flags", [
    ("add", 0x7F, 0x01, "", 0x80, "HVN"),     # +127 + 1 overflows: V, N; S = N ^ V = 0; bit 3 carries: H
    ("add", 0xFF, 0x01, "", 0x00, "HZC"),     # -1 + 1 = 0 with carry out; no signed overflow
    ("add", 0x80, 0x80, "", 0x00, "CZVS"),    # -128 + -128: carry, overflow, zero; S = N ^ V = 1
    ("add", 0x08, 0x08, "", 0x10, "H"),       # carry from bit 3 only
    ("adc", 0x00, 0xFF, "C", 0x00, "HZC"),    # 0 + 255 + 1
    ("adc", 0x10, 0x20, "", 0x30, ""),
    ("sub", 0x00, 0x01, "", 0xFF, "CHNS"),    # borrow out of bits 3 and 7; -1: N, S
    ("sub", 0x80, 0x01, "", 0x7F, "VSH"),     # -128 - 1 overflows to +127: V, S = N ^ V
    ("sub", 0x05, 0x05, "", 0x00, "Z"),
    ("sbc", 0x05, 0x05, "Z", 0x00, "Z"),      # a zero result keeps Z ...
    ("sbc", 0x05, 0x05, "", 0x00, ""),        # ... and does not set it
    ("sbc", 0x00, 0x00, "CZ", 0xFF, "CHNS"),  # 0 - 0 - 1; a non-zero result clears Z
    ("and", 0xF0, 0x0F, "CH", 0x00, "CHZ"),   # V cleared, C and H unchanged
    ("or", 0x80, 0x01, "", 0x81, "NS"),
    ("eor", 0xFF, 0x0F, "V", 0xF0, "NS"),
])
def test_two_register_arithmetic_sets_the_flags_the_manual_defines(op, d, r, c_in, result, flags):
    m, cycles = execute([f"{op} r16, r17"], {16: d, 17: r}, c_in)
    assert m.r[16, 0] == result and m.r[17, 0] == r
    assert same(set_flags(m), flags), set_flags(m)
    assert cycles[0] == 1 + 4   # one cycle, then RET's four


@pytest.mark.parametrize("line, d, r, c_in, result, flags", [
    ("cp r16, r17", 0x00, 0x01, "", 0x00, "CHNS"),       # the flags of 0 - 1; r16 kept
    ("cpc r16, r17", 0x01, 0x00, "CZ", 0x01, "Z"),       # 1 - 0 - 1 = 0: Z kept set, no borrow
    ("cpi r16, 0x80", 0x7F, 0, "", 0x7F, "CVN"),         # +127 - (-128) overflows; no borrow at bit 3
    ("subi r16, 0x10", 0x10, 0, "", 0x00, "Z"),
    ("sbci r16, 0x00", 0x00, 0, "C", 0xFF, "CHNS"),       # 0 - 0 - 1
])
def test_compares_and_immediates(line, d, r, c_in, result, flags):
    m, _ = execute([line], {16: d, 17: r}, c_in)
    assert m.r[16, 0] == result
    assert same(set_flags(m), flags), set_flags(m)


def test_a_multi_byte_compare_is_signed_through_its_chain():
    """0x0100 against 0x00FF (cp, cpc): the low byte borrows, the high byte absorbs it; the
    pair is >= (BRGE taken, 2 cycles) and not equal (Z clear, as SBC / CPC leave it)."""
    lines = ["cp r16, r18", "cpc r17, r19", "brge 1f", "ldi r20, 1", "1:"]
    m, cycles = execute(lines, {16: 0x00, 17: 0x01, 18: 0xFF, 19: 0x00, 20: 0})
    assert m.r[20, 0] == 0 and not m.sreg[1, 0] and not m.sreg[0, 0]
    assert cycles[0] == 1 + 1 + 2 + 4
    m, cycles = execute(lines, {16: 0xFF, 17: 0xFF, 18: 0x00, 19: 0x00, 20: 0})   # -1 < 0: not taken
    assert m.r[20, 0] == 1 and cycles[0] == 1 + 1 + 1 + 1 + 4


@pytest.mark.parametrize("op, d, c_in, result, flags", [
    ("clr", 0x5A, "CH", 0x00, "CHZ"),    # EOR Rd, Rd: S V N cleared, Z set, C H unchanged
    ("tst", 0x80, "", 0x80, "NS"),       # AND Rd, Rd: register unchanged
    ("com", 0x00, "", 0xFF, "CNS"),      # C is always set
    ("neg", 0x01, "", 0xFF, "CHNS"),     # 0 - 1
    ("neg", 0x80, "", 0x80, "CVN"),      # -(-128) overflows; S = N ^ V = 0
    ("neg", 0x00, "C", 0x00, "Z"),       # C = (result != 0)
    ("inc", 0x7F, "C", 0x80, "CVN"),     # V at 0x7F -> 0x80; C unchanged
    ("dec", 0x80, "", 0x7F, "VS"),
    ("dec", 0x01, "", 0x00, "Z"),
    ("lsl", 0x88, "", 0x10, "CHVS"),     # C = bit 7, H = bit 3, V = N ^ C, S = N ^ V
    ("lsl", 0x40, "", 0x80, "NV"),
    ("rol", 0x80, "C", 0x01, "CVS"),     # old C into bit 0
    ("lsr", 0x01, "", 0x00, "CZVS"),     # N = 0, V = N ^ C = 1
    ("ror", 0x02, "C", 0x81, "NV"),      # old C into bit 7, bit 0 (0) into C
    ("asr", 0x81, "", 0xC0, "CNS"),      # sign kept; V = N ^ C = 0
    ("swap", 0x1F, "CZ", 0xF1, "CZ"),    # no flags
])
def test_one_register_operations(op, d, c_in, result, flags):
    m, _ = execute([f"{op} r20"], {20: d}, c_in)
    assert m.r[20, 0] == result
    assert same(set_flags(m), flags), set_flags(m)


@pytest.mark.parametrize("op, d, r, product, flags", [
    ("mul", 0xFF, 0xFF, 0xFE01, "C"),       # 255 * 255: C = bit 15
    ("mul", 0x00, 0x05, 0x0000, "Z"),
    ("muls", 0xFF, 0xFF, 0x0001, ""),       # -1 * -1
    ("muls", 0x80, 0x7F, 0xC080, "C"),      # -128 * 127 = -16256
    ("muls", 0x80, 0x80, 0x4000, ""),       # -128 * -128 = 16384
    ("mulsu", 0xFF, 0xFF, 0xFF01, "C"),     # -1 * 255 = -255
    ("mulsu", 0x7F, 0xFF, 0x7E81, ""),      # 127 * 255 = 32385
])
def test_products_go_to_r1_r0_with_c_and_z(op, d, r, product, flags):
    m, cycles = execute([f"{op} r16, r17"], {16: d, 17: r}, "NVS")   # N V S H unchanged
    assert word(m, 0) == product
    assert same(set_flags(m), flags + "NVS"), set_flags(m)
    assert cycles[0] == 2 + 4


@pytest.mark.parametrize("op, value, k, result, flags", [
    ("adiw", 0xFFFF, 1, 0x0000, "ZC"),
    ("adiw", 0x7FFF, 1, 0x8000, "VN"),
    ("sbiw", 0x0000, 1, 0xFFFF, "CNS"),
    ("sbiw", 0x8000, 1, 0x7FFF, "VS"),
])
def test_word_immediates(op, value, k, result, flags):
    m, cycles = execute([f"{op} r24, {k}"], {24: value & 0xFF, 25: value >> 8})
    assert word(m, 24) == result
    assert same(set_flags(m), flags), set_flags(m)
    assert cycles[0] == 2 + 4


def test_moves_load_immediates_and_leave_the_flags():
    m, cycles = execute(["mov r2, r16", "movw r4, r16", "ldi r18, 200"], {16: 7, 17: 9}, "CZNVSH")
    assert (m.r[2, 0], m.r[4, 0], m.r[5, 0], m.r[18, 0]) == (7, 7, 9, 200)
    assert same(set_flags(m), "CZNVSH")
    assert cycles[0] == 3 + 4


def test_memory_through_y_and_z_the_stack_and_the_flash():
    """STD / LDD at Y+q and Z+q (2 cycles each), PUSH then POP (2 each, SP back where it
    was), LPM from a flash table with Z post-incremented (3 each)."""
    lines = ["ldi r28, 0x10", "ldi r29, 0x01", "ldi r30, 0x00", "ldi r31, 0x02",   # Y = 0x0110, Z = 0x0200
             "std Y+5, r16", "std Z+63, r17", "ldd r18, Y+5", "ldd r19, Z+63",
             "push r16", "push r17", "pop r20", "pop r21",
             "ldi r30, lo8(table)", "ldi r31, hi8(table)", "lpm r22, Z+", "lpm r23, Z"]
    m, cycles = execute(lines, {16: 0xAB, 17: 0xCD}, flash={"table": (0x1FF, bytes([0x34, 0x12]))})
    assert m.data[0x115, 0] == 0xAB and m.data[0x23F, 0] == 0xCD
    assert (m.r[18, 0], m.r[19, 0]) == (0xAB, 0xCD)
    assert (m.r[20, 0], m.r[21, 0]) == (0xCD, 0xAB)   # last in, first out
    assert (m.r[22, 0], m.r[23, 0]) == (0x34, 0x12)
    assert word(m, 30) == 0x200   # 0x1FF + 1: the carry into r31
    assert m.sp[0] == RAMEND   # CALL's two bytes popped by RET
    assert cycles[0] == 6 * 1 + 4 * 2 + 4 * 2 + 2 * 3 + 4


def test_branches_skips_and_jumps_take_their_cycles():
    """Branch taken 2, not taken 1; SBRC / SBRS skip a one-word instruction in 2, else 1 and
    the instruction's; RJMP 2; OUT 1 (logged, as simavr's harness logs GPIOR0)."""
    lines = ["tst r16", "breq 1f", "ldi r20, 1", "1:", "sbrc r16, 7", "ldi r21, 1", "sbrs r16, 7", "ldi r22, 1",
             "rjmp 2f", "ldi r23, 1", "2:", "out 0x1e, r16"]
    m, cycles = execute(lines, {16: np.array([0x00, 0x80]), 20: 0, 21: 0, 22: 0, 23: 0}, n=2)
    # case 0 (r16 = 0): breq taken, bit 7 clear: sbrc skips, sbrs runs its ldi
    assert [m.r[r, 0] for r in (20, 21, 22, 23)] == [0, 0, 1, 0]
    assert cycles[0] == 1 + 2 + 2 + 1 + 1 + 2 + 1 + 4
    # case 1 (r16 = 0x80): breq not taken, bit 7 set: sbrc runs its ldi, sbrs skips
    assert [m.r[r, 1] for r in (20, 21, 22, 23)] == [1, 1, 0, 0]
    assert cycles[1] == 1 + 1 + 1 + 1 + 1 + 2 + 2 + 1 + 4
    address, cases, values, at = m.io_writes[0]
    assert address == 0x1E and list(values) == [0x00, 0x80] and list(at) == [9, 9]   # the cycle at the OUT's start


@pytest.mark.parametrize("sequence, signed_a, sign_byte", [(M16_SEQUENCE, True, False), (MUS_SEQUENCE, False, False),
                                                           (M8X16_SEQUENCE, True, True)])
def test_the_product_sequences_compute_exact_products(sequence, signed_a, sign_byte):
    """The MUL/MULS/MULSU sequences of codegen.fixed.primitives, run on 4000 random operand
    pairs at once (and the extremes): the 32-bit result is the exact product (for M8X16, of a
    signed byte, the low byte of a, with b)."""
    names = {"a0": "r16", "a1": "r17", "b0": "r18", "b1": "r19", "z": "r26",
             "o0": "r2", "o1": "r3", "o2": "r4", "o3": "r5"}
    rng = np.random.default_rng(3)
    lo = -128 if sign_byte else -(1 << 15) if signed_a else 0
    hi = 127 if sign_byte else (1 << 15) - 1 if signed_a else (1 << 16) - 1
    a = np.concatenate([[lo, hi, lo, hi, 0], rng.integers(lo, hi + 1, 4000)])
    b = np.concatenate([[-(1 << 15), -(1 << 15), (1 << 15) - 1, (1 << 15) - 1, -1], rng.integers(-(1 << 15), 1 << 15, 4000)])
    m, _ = execute(render_sequence(sequence, names), {16: a, 17: a >> 8, 18: b, 19: b >> 8}, n=len(a))
    assert np.array_equal(m.registers([2, 3, 4, 5]), a * b)
    assert not m.r[1].any()   # the sequences end with r1 cleared again


def test_outside_the_subset_or_sram_is_refused():
    with pytest.raises(ValueError, match="not an opcode"):
        parse(["fmul r16, r17"])
    with pytest.raises(ExecError, match="outside SRAM"):
        execute(["ldi r28, 0x10", "ldi r29, 0x00", "ldd r16, Y+0"])   # 0x0010: a register's address
    with pytest.raises(ExecError, match="no label"):
        Program.of([Ins("rjmp", (3,))])


def test_the_opcode_table_names_the_flags_the_executor_writes():
    """avr_ir.OPCODES says which flags each opcode writes (what the liveness pass kills): on
    2000 random operands and flags, an opcode changes no flag outside its list, and changes
    each one on it in some case (the table and the executor agree)."""
    from kappa.codegen.fixed.avr_ir import OPCODES

    rng = np.random.default_rng(5)
    n = 2000
    regs = {16: rng.integers(0, 256, n), 17: rng.integers(0, 256, n), 24: rng.integers(0, 256, n),
            25: rng.integers(0, 256, n)}
    before = rng.integers(0, 2, (8, n)).astype(bool)
    lines = {"rr": "{op} r16, r17", "r": "{op} r16", "rk": "{op} r16, 0x5A", "pk": "{op} r24, 17"}
    checked = 0
    for op, spec in OPCODES.items():
        if spec.form not in lines or spec.kind not in ("alu", "multiply", "move"):
            continue
        items = [Directive("f:"), *parse([lines[spec.form].format(op=op)]), Ins("ret")]
        m = Machine(n)
        for r, v in regs.items():
            m.r[r] = v
        m.sreg[:] = before
        m.call(items, "f", call_cycles=0)
        changed = {f for bit, f in enumerate("CZNVSHTI") if np.any(m.sreg[bit] != before[bit])}
        assert changed == set(spec.flags), (op, changed, spec.flags)
        checked += 1
    assert checked >= 30


def test_a_flag_read_later_keeps_its_producer_across_other_flags():
    """Liveness is per flag: CLR writes S V N Z but not the carry, so an ADD whose sum is dead
    stays when an ADC after the CLR reads its carry; without the ADC it goes."""
    from kappa.codegen.fixed.avr_peephole import drop_dead
    from kappa.codegen.fixed.avr_ir import render_all

    lines = ["add r5, r6", "clr r7", "adc r8, r9", "std Y+0, r8", "std Y+1, r7", "ret"]
    assert list(render_all(drop_dead(parse(lines)))) == lines
    assert list(render_all(drop_dead(parse(lines[:1] + lines[1:2] + lines[3:])))) == lines[1:2] + lines[3:]
