"""The fixed-point step as generated AVR assembly (codegen.fixed.avr_asm).

On the AVR kappa_step_q is assembly generated from the same program as the C step; everywhere
else (and with -DKAPPA_STEP_C) it is the C. The assembly must compute the integers of
codegen.fixed.int_model bit for bit: the bench runs both builds on the emulated ATmega328P on
the recorded samples, the box corners and 4500 random cases drawn on the target in three
parameter sets (one with a control weight, where the law's product with kappa_w < 1 runs instead
of the exactly-1 bypass the defaults take). Cycle counts are exact simavr cycles.
"""

import copy
from dataclasses import replace

import numpy as np
import pytest

from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import avr_asm, int_model
from kappa.codegen.fixed.avr_peephole import (add_to_cleared, compare_with_zero, drop_dead, forward_copies, path_cycles,
                                       peephole, static_cycles, zero_once)
from kappa.host.bench_avr import fixed_benchmark
from kappa.host.bench_cases import CHECKS, RANDOM_CASES, SIGNALS, check_cases, parameter_sets
from kappa.codegen.fixed.backend import assembly_step, cached_build, derived_formats, state_aliases, step_layout
from kappa.codegen.fixed.program import FNode
from kappa.codegen.specs import load_spec
from support.fixed import model_feed
from kappa.host import emulator

pytestmark = pytest.mark.slow



@pytest.fixture(scope="module")
def build(spec):
    return cached_build(spec)


def test_default_step_is_assembly_on_the_avr_and_c_elsewhere(build):
    source = build.files["kappa_controller_fixed.c"]
    assert build.report["avr_step"].startswith("AVR assembly")
    assert ".pushsection .text.kappa_step_q" in source
    guard = source.index("#if defined(__AVR__) && defined(__AVR_HAVE_MUL__) && !defined(KAPPA_STEP_C)")
    c_step = source.index("int16_t kappa_step_q(kappa_q_t *q")
    assert guard < source.index("#else", guard) < c_step < source.index("#endif", c_step)
    # every struct offset the assembly relies on is checked by the compiler
    for struct, field, offset in step_layout(build.design, build.design.chosen.program,
                                             derived_formats(build.design, build.design.chosen.program)).fields:
        assert f"(offsetof({struct}, {field}) == {offset})" in source


def test_switched_off_or_unsupported_means_the_c_step(build):
    design = copy.copy(build.design)
    design.fixed = replace(design.fixed, step_asm=False)
    program = design.chosen.program
    step, note = assembly_step(design, step_layout(design, program, derived_formats(design, program)))
    assert step is None and note.startswith("the C step")
    program = build.design.chosen.program
    odd = replace(program, nodes=program.nodes + (FNode(kind="fabs", fmt=program.nodes[2].fmt, args=(2,)),))
    layout = step_layout(build.design, program, derived_formats(build.design, program))
    with pytest.raises(avr_asm.AsmUnsupported, match=f"node {len(program.nodes)} \\(fabs\\)"):
        avr_asm.emit_step(odd, layout)


def test_peephole_drops_only_redundant_clears():
    lines = ["clr r26", "mul r16, r18", "movw r2, r0", "clr r1", "ldd r18, Z+2",
             "clr r26", "mul r16, r18", "movw r4, r0", "clr r1", "adc r5, r1",
             "movw r26, r24", "clr r26", "mul r16, r18", "clr r1", "1:", "mul r16, r18", "clr r1"]
    out = peephole(lines)
    # r26 still zero: the second clear goes; after movw r26 it stays
    assert [x for x in out if x == "clr r26"] == ["clr r26", "clr r26"]
    # r1 next written by a product: dropped; read as zero (adc), or a label between: kept
    assert out.count("clr r1") == 3
    assert out[out.index("adc r5, r1") - 1] == "clr r1"
    assert out[-1] == "clr r1" and out[out.index("1:") - 1] == "clr r1"


def test_one_clear_of_the_product_zero_serves_every_product():
    """zero_once: when only clears write r26, one at the start does (labels or not); another
    write of r26, or a clear whose flags something reads, keeps them all."""
    lines = ["ldd r18, Y+0", "clr r26", "mul r16, r18", "sbc r3, r26", "1:", "clr r26", "muls r16, r17",
             "adc r4, r26"]
    assert zero_once(lines) == ["clr r26"] + [x for x in lines if x != "clr r26"]
    assert zero_once(lines + ["movw r26, r30"]) == lines + ["movw r26, r30"]
    assert zero_once(["clr r26", "adc r4, r1"]) == ["clr r26", "adc r4, r1"]
    assert zero_once(["clr r26", "2:", "mul r16, r18"]) == ["clr r26", "2:", "mul r16, r18"]   # flags unknown there
    assert zero_once(["mul r16, r18"]) == ["mul r16, r18"]   # no product zero: no clear added


def test_static_cycles_count_each_instruction_once_by_the_datasheet():
    """ATmega328P datasheet, instruction set summary: LDD/STD/MUL/PUSH/POP/ADIW/RJMP 2, LPM 3,
    RET 4, the rest 1; a branch 1 (not taken). Labels, comments and directives are free."""
    lines = ["push r2", "ldd r18, Y+3", "mul r18, r19", "add r2, r0", "adiw r26, 2", "brne 1f", "rjmp 2f",
             "1:", "lpm r0, Z+", "std Z+1, r2", "2:", "; a comment", ".size f, .-f", "pop r2", "ret"]
    assert static_cycles(lines) == 2 + 2 + 2 + 1 + 2 + 1 + 2 + 3 + 2 + 2 + 4


def test_default_step_reads_every_field_from_y_or_z_and_clears_r26_once(build):
    """kappa_q_t puts the state, inputs and outputs behind one pointer: no X address is set up,
    r26 is the products' zero from the entry, the torque clamp tests the torque's sign before
    it loads a bound, and the exactly-1 test of kappa_w reads one byte."""
    lines = instructions(default_step(build).lines)
    assert not [x for x in lines if "X" in x.split(" ", 1)[-1] or x.startswith("movw r26")]
    assert lines.count("clr r26") == 1
    sign_tests = [x for what, body in node_sections(build).values() if what.startswith(("fmax", "fmin"))
                  for x in body if x.startswith(("brpl", "brmi"))]
    assert len(sign_tests) == 2
    kappa_w = [x for x in lines if x.startswith("ldd r27, Z+")]
    assert len(kappa_w) == 1


def test_the_return_copy_reads_each_byte_before_it_overwrites_it():
    """The returned value kept in registers is copied to r22-r25 byte 0 first (movw where
    pairs align); a byte that an earlier move overwrites falls back to the read back."""
    assert avr_asm._copy_in_order([22, 23, 24, 25], [24, 25, 14, 15])   # movw r22, r24 first
    assert avr_asm._copy_in_order([24, 25], [24, 25])
    assert not avr_asm._copy_in_order([24, 25], [23, 24])   # mov r24, r23 would lose r24
    assert not avr_asm._copy_in_order([24, 25], [25, 24])


def test_dead_instructions_go_and_everything_read_stays():
    """drop_dead: a result nothing reads on any path goes; a result read later, on a branch's
    taken path, through the flags or at the return stays, and so do stores."""
    lines = ["mov r18, r23", "lsl r18", "sbc r18, r18",   # a sign byte never read: all three go
             "ldi r18, 5", "st X+, r18",
             "lsl r22", "rol r23",                        # r22 dead, but rol reads the carry
             "std Y+1, r23",
             "mov r16, r2",                               # read only where the branch goes
             "cp r4, r1", "brge 1f", "mov r16, r3", "1:", "std Y+0, r16",
             "mov r17, r5", "rjmp 2f", "mov r9, r6",     # r9: not read (nor reached)
             "2:", "mov r24, r17", "clr r25", "mov r2, r7", "ret"]   # r24:25 are the result
    out = drop_dead(lines)
    assert out == ["ldi r18, 5", "st X+, r18", "lsl r22", "rol r23", "std Y+1, r23", "mov r16, r2",
                   "cp r4, r1", "brge 1f", "mov r16, r3", "1:", "std Y+0, r16", "mov r17, r5",
                   "rjmp 2f", "2:", "mov r24, r17", "clr r25", "ret"]
    # without the store after the label, r16's first value is read on neither path: it goes
    assert drop_dead(["mov r16, r2", "cp r4, r1", "brge 1f", "mov r16, r3", "1:", "ret"]) == \
        ["cp r4, r1", "brge 1f", "1:", "ret"]
    # an instruction the table does not know is taken to read everything: what precedes it stays
    assert drop_dead(["mov r16, r2", "swap r3", "fmul r16, r17", "ret"]) == ["mov r16, r2", "swap r3", "fmul r16, r17", "ret"]
    assert drop_dead(["mov r16, r2", "swap r3", "ret"]) == ["ret"]
    # the returned registers are read at the return: r22:23 only for a 32-bit result
    loads = ["ld r22, X+", "ld r23, X", "ret"]
    assert drop_dead(loads) == ["ret"] and drop_dead(loads, ("r22", "r23", "r24", "r25")) == loads
    with pytest.raises(ValueError, match="does not branch forward"):   # the pass assumes it
        drop_dead(["1:", "cp r4, r1", "brge 1b", "ret"])


def test_a_borrow_only_subtraction_becomes_a_compare_with_the_zero():
    """The low byte of 0 - x that only lends its borrow to the next byte: the SUB whose
    difference nothing reads becomes CP (same flags), CP of a just-cleared register compares
    with r26 (zero from the entry on), and the clear goes; with another writer of r26, or a
    difference that is read, everything stays."""
    lines = ["clr r26", "ldd r18, Y+0", "ldd r19, Y+1", "clr r22", "sub r22, r18", "sbc r23, r19",
             "adc r23, r26", "std Y+2, r23", "ret"]   # r26 read as a product sequence reads it
    out = drop_dead(compare_with_zero(drop_dead(lines)))
    assert out == ["clr r26", "ldd r18, Y+0", "ldd r19, Y+1", "cp r26, r18", "sbc r23, r19", "adc r23, r26",
                   "std Y+2, r23", "ret"]
    assert lines[4] == "sub r22, r18"   # the input is not changed
    read = lines[:7] + ["std Y+3, r22"] + lines[7:]
    assert drop_dead(compare_with_zero(drop_dead(read))) == read
    written = lines[:7] + ["mov r26, r23", "std Y+4, r26"] + lines[7:]   # r26 no longer only zero
    assert drop_dead(compare_with_zero(drop_dead(written))) == (written[:4] + ["cp r22, r18"] + written[5:])


def instructions(lines: list[str]) -> list[str]:
    """The lines without their comments."""
    return [x.split(";")[0].strip() for x in lines]


def test_a_copy_of_a_dying_register_is_computed_in_it():
    """forward_copies: `mov rC, rA` where rA dies, after a straight run that makes rA afresh and
    never touches rC: the run computes in rC instead and the MOV goes (one cycle). It stays
    where rC is read in the run, rA is read after the MOV, a label is in the run, an instruction
    of the run cannot take rC (LDI into r2-r15), reads rA as a pointer's half, or the run's first
    write may be skipped."""
    run = ["mov r14, r25", "lsl r14", "sbc r14, r14            ; 0xFF if negative", "movw r12, r24",
           "mov r18, r14", "rol r18", "std Y+0, r18", "ret"]
    assert instructions(forward_copies(run)) == ["mov r18, r25", "lsl r18", "sbc r18, r18", "movw r12, r24", "rol r18",
                                         "std Y+0, r18", "ret"]
    assert forward_copies(run)[2].endswith("; 0xFF if negative")
    kept = [run[:4] + ["add r12, r18"] + run[4:],            # r18 read before the copy
            run[:5] + ["std Y+1, r14"] + run[5:],            # r14 read after it
            run[:1] + ["1:"] + run[1:],                      # not one straight run
            ["ldi r20, 3", "add r20, r2", "mov r8, r20", "std Y+0, r8", "ret"],   # no LDI r8
            ["ldi r20, 3", "sbrc r2, 7", "ldi r20, 4", "mov r16, r20", "std Y+0, r16", "ret"],
            ["ldi r30, 4", "ldd r20, Z+1", "mov r18, r30", "std Y+0, r18", "std Y+1, r20", "ret"]]   # Z reads r30
    for lines in kept:
        assert forward_copies(lines) == lines, lines
    assert forward_copies(["ldi r20, 3", "add r20, r2", "mov r16, r20", "std Y+0, r16", "ret"]) == \
        ["ldi r16, 3", "add r16, r2", "std Y+0, r16", "ret"]


def test_an_addition_to_a_cleared_byte_is_a_copy():
    """add_to_cleared: `clr rA; add rA, rB` is `mov rA, rB` and leaves no carry, so the next
    ADC is an ADD (one cycle less); without an ADC after it, only where no path reads the
    ADD's flags."""
    lines = ["clr r13", "add r13, r14", "adc r24, r15", "adc r25, r22", "std Y+4, r13", "ret"]
    assert add_to_cleared(lines) == ["mov r13, r14", "add r24, r15", "adc r25, r22", "std Y+4, r13", "ret"]
    alone = ["clr r13", "add r13, r14", "std Y+4, r13"]
    assert add_to_cleared(alone + ["ret"]) == ["mov r13, r14", "std Y+4, r13", "ret"]
    flags = alone + ["breq 1f", "std Y+5, r1", "1:", "ret"]   # the Z flag of the sum is read
    assert add_to_cleared(flags) == flags
    assert add_to_cleared(["clr r13", "add r13, r13", "ret"]) == ["clr r13", "add r13, r13", "ret"]


def test_a_skipped_instruction_may_not_run():
    """SBRC / SBRS: the next instruction (one word here) runs or not, so what it writes does not
    end what was there before, and it stays. The skip takes 1 cycle and the next instruction's,
    or 2 (datasheet)."""
    lines = ["ldi r27, 11", "sbrc r9, 7", "ldi r27, 245", "std Y+11, r27", "ret"]
    assert drop_dead(lines) == lines
    assert drop_dead(lines[:1] + lines[2:]) == lines[2:]   # without the skip the first LDI is dead
    assert path_cycles(lines) == (1 + 2 + 2 + 4, 1 + 2 + 2 + 4)
    assert path_cycles(["sbrc r9, 7", "lpm", "ret"]) == (2 + 4, 1 + 3 + 4)


def test_rounding_to_nearest_at_a_byte_lends_bit_7_as_the_carry(build):
    """A value rounded to nearest and narrowed by whole bytes (rd - xh2 into Q6.9): of x +
    2^(8k - 1) the byte that falls off only lends its bit 7, so LSL puts that in the carry and
    ADC r1 adds it to the kept bytes; no immediate is loaded (3 cycles for two bytes, not 4)."""
    program = build.design.chosen.program
    rounded = [i for i, n in enumerate(program.nodes)
               if n.kind in ("add", "sub") and n.rounding == "nearest" and n.post < 0 and n.post % 8 == 0]
    assert rounded
    sections = node_sections(build)
    for i in rounded:
        body = sections[f"t{i}"][1]
        k = next(k for k, x in enumerate(body) if x.startswith("lsl "))
        kept = program.nodes[i].fmt.w // 8
        assert [x.split(",")[1].strip() for x in body[k + 1:k + 1 + kept]] == ["r1"] * kept, body
        assert all(x.startswith("adc ") for x in body[k + 1:k + 1 + kept]), body
        assert not [x for x in body if x.startswith("ldi ")], body


def test_the_unit_bypass_shifts_its_dying_operand_in_place(build):
    """kappa_w = 1 skips its product: u_unc, which nothing reads after it, is shifted in its own
    registers and its kept bytes copied to the result's; the byte that falls off is never
    copied (the scratch register r27 is not used on that path)."""
    full = default_step(build).lines
    lines = instructions(full)
    start = next(k for k, x in enumerate(full) if avr_asm.NOT_ONE in x)
    end = next(k for k in range(start, len(lines)) if lines[k].startswith("rjmp "))
    bypass = lines[start + 1:end]
    assert bypass and not [x for x in bypass if "r27" in x], bypass
    moves = [x for x in bypass if x.startswith("mov ")]
    assert len(moves) == 4, bypass   # the sign byte's, and three kept bytes


def test_early_saturation_moves_the_stored_state_up_and_keeps_the_integers(build):
    """The stored x3 = sat(xh3) follows xh3 (still in registers), or xh3's last other use,
    and each reordered program computes the same integers as the original on 2000 random
    cases inside the box."""
    design = build.design
    program = design.chosen.program
    moved, names = avr_asm.early_saturation(program, state_aliases(design))
    assert sorted(names) == list(range(len(program.nodes))) and names != tuple(range(len(program.nodes)))
    x3 = moved.outputs[(design.out_port["state_next"], 2)]
    assert moved.nodes[x3].kind == "sat" and moved.nodes[x3].args[0] == x3 - 1
    feed = model_feed(build, 2000, 3)
    want, _ = int_model.run(program, feed, check_containers=False)
    got, _ = int_model.run(moved, feed, check_containers=False)
    assert want.keys() == got.keys() and all(np.array_equal(want[k], got[k]) for k in want)
    # the other placement: after the argument's last other use, the same integers again
    late, _ = avr_asm.early_saturation(program, state_aliases(design), after_last_use=True)
    x3 = late.outputs[(design.out_port["state_next"], 2)]
    xh3 = late.nodes[x3].args[0]
    assert max(k for k, n in enumerate(late.nodes) if xh3 in n.args and k != x3) < x3
    got, _ = int_model.run(late, feed, check_containers=False)
    assert all(np.array_equal(want[k], got[k]) for k in want)


def check_case_values(build) -> list[np.ndarray]:
    """int_model's value of every node on the bench's check cases (host.bench_cases.
    check_cases), the derived constants at the defaults."""
    design = build.design
    program = design.chosen.program
    states, inputs = check_cases(build, CHECKS)
    feed = {(design.port["state"], e): states[:, e] for e in range(3)}
    feed.update({(design.port[n], 0): inputs[:, j] for j, n in enumerate(SIGNALS)})
    derived = design.controller.derived_values()
    for e, fmt in enumerate(derived_formats(design, program)):
        feed[(design.port["derived"], e)] = np.full(len(states), fmt.quantise(float(derived[e])))
    return int_model.run(program, {k: v for k, v in feed.items() if k in program.input_formats})[1]


def default_step(build) -> avr_asm.AsmStep:
    """The assembly step of the build's design (the one its C file holds)."""
    design = build.design
    program = design.chosen.program
    return assembly_step(design, step_layout(design, program, derived_formats(design, program)))[0]


def node_sections(build) -> dict[str, tuple[str, list[str]]]:
    """The default step's instructions by node: name -> (what the node is, e.g. "mul m16
    Q6.25 (int32)", its instructions), from the "; t8 = ..." comment that opens each node."""
    lines = default_step(build).lines
    sections, current = {}, None
    for line in lines:
        code, _, comment = line.partition(";")
        if not code.strip() and " = " in comment:
            current = comment.split("=")[0].strip()
            sections[current] = (comment.split("=", 1)[1].strip(), [])
        elif current and code.strip():
            sections[current][1].append(code.strip())
    return sections


def test_stored_saturations_copy_nothing_and_the_bench_reaches_both_bounds(build):
    """A saturation that is only stored (each ESO state) stores its argument's registers or a
    bound's bytes, with no copy of the argument (only its top byte goes to r27, for the one
    unsigned compare); its bounds are whole steps of the top byte (program.
    aligned_saturation), so it compares no other byte; lo and hi differ in the top byte alone,
    so one store of the bound serves both sides, the argument's sign bit picking its top byte
    (SBRC); and the bench's check cases (host.bench_cases.check_cases) take each one to
    both bounds and inside (int_model at the defaults), so the target's zero mismatches cover
    all three stores."""
    design = build.design
    program = design.chosen.program
    sats = {name: body for name, (what, body) in node_sections(build).items() if what.startswith("sat ")}
    assert len(sats) == 3
    for name, body in sats.items():
        assert [x for x in body if x.startswith(("mov ", "movw "))] == [body[0]], name
        assert body[0].startswith("mov r27, ") and body[1].startswith("subi r27, "), name
        assert not [x for x in body if x.startswith(("cp ", "cpc "))], name
        assert sum(x.startswith("std ") for x in body) == 2 * 4, name   # the argument, the bound
        top = body[0].split(", ")[1]
        assert [x for x in body if x.startswith("sbrc ")] == [f"sbrc {top}, 7"], name
    values = check_case_values(build)
    for i in design.state_nodes(program):
        n, v = program.nodes[i], values[i]
        assert np.any(v == n.lo_q) and np.any(v == n.hi_q) and np.any((v > n.lo_q) & (v < n.hi_q)), i


def test_clamps_test_one_sign_and_the_bench_reaches_both_bounds(build):
    """fmax(x, lo) then fmin(., hi) with lo <= 0 <= hi (the innovation limit, the torque
    clamp): one sign test of x, and each path compares x with one bound only; the bench's
    check cases take both clamps to both bounds and inside (int_model at the defaults)."""
    design = build.design
    program = design.chosen.program
    lines = instructions(default_step(build).lines)
    pairs = [(i, k) for k, m in enumerate(program.nodes) if m.kind == "fmin"
             for i in m.args if program.nodes[i].kind == "fmax"]
    assert len(pairs) == 2
    sections = node_sections(build)
    for i, k in pairs:
        body = sections[f"t{i}"][1]
        assert sum(x.startswith("tst ") for x in body) == 1 and sum(x.startswith("brmi ") for x in body) == 1
    assert not [x for x in lines if x.startswith("brpl ")]
    values = check_case_values(build)
    for i, k in pairs:
        n, m = program.nodes[i], program.nodes[k]
        a = next(j for j, x in enumerate(n.args) if program.nodes[x].kind in ("const", "in"))   # lo
        b = 1 - m.args.index(i)   # hi
        lo = int_model.sh(values[n.args[a]], n.align[a])
        hi = int_model.sh(int_model.sh(values[m.args[b]], m.align[b]), m.post, m.rounding)
        inside = (values[i] > lo) & (int_model.sh(values[i], m.post, m.rounding) < hi)
        assert np.any(values[i] == lo) and np.any(values[k] == hi) and np.any(inside), (i, k)


def test_a_24_bit_factor_multiplies_its_top_byte_alone(build):
    """x3 + u is stored a byte coarser for its product with ts b (the drift budget allows it), so
    that 32 x 16 product's wide factor is proven to fit 24 bits: its top byte is only a sign,
    and the assembly multiplies the third byte alone (one MULSU and one MULS, M8X16_SEQUENCE)
    where the other 32 x 16 product takes four. The overflow proof checks the 24-bit container,
    and the bench's check cases give that byte both signs and more than a sign, so the target's
    zero mismatches cover the sequence."""
    design = build.design
    program = design.chosen.program
    wide = [i for i, n in enumerate(program.nodes) if n.kind == "mul" and any(n.fits24)]
    assert len(wide) == 1 and program.nodes[wide[0]].prim == "m32x16"
    i = wide[0]
    check = next(c for c in design.chosen.checks if c.node == i and c.what == "product operand 0 (24 bits)")
    assert check.ok and check.limit == 2**23 - 1
    sections = node_sections(build)
    products = sorted(sum(x.split()[0] in ("mul", "muls", "mulsu") for x in body)
                      for what, body in sections.values() if what.startswith("mul m32x16"))
    assert products == [6, 8]
    # the third byte is multiplied where it is (no copy into r16-r23), and the sum with the
    # product works in the product's registers (its other operand, xh2, is read again later)
    body = sections[f"t{i}"][1]
    assert not [x for x in body if x.split()[0] in ("mov", "movw") and 16 <= int(x.split()[1][1:-1]) <= 23], body
    total = next(k for k, m in enumerate(program.nodes) if m.kind == "add" and i in m.args)
    assert not [x for x in sections[f"t{total}"][1] if x.startswith("movw ")], sections[f"t{total}"]
    third = check_case_values(build)[program.nodes[i].args[0]] >> 16
    assert np.any(third >= 1) and np.any(third <= -2)


@pytest.fixture(scope="module")
def side_by_side(spec):
    return {c: fixed_benchmark(spec, c_step=c) for c in (False, True)}


@pytest.mark.avr
def test_assembly_and_c_steps_equal_the_model_on_the_target(side_by_side, spec):
    n_sets = len(parameter_sets(spec))
    for c_step, r in side_by_side.items():
        assert r["random_cases"] == n_sets * RANDOM_CASES
        assert r["compared_values"] >= 8 * n_sets * RANDOM_CASES
        assert r["mismatches"] == 0, f"{'C' if c_step else 'assembly'} step differs from the model"


@pytest.mark.avr
def test_assembly_step_takes_at_most_85_percent_of_the_c_step(side_by_side):
    """Exact cycles on the same inputs (982 for avr-gcc's code, 600 for the assembly when this
    was written)."""
    asm, c = max(side_by_side[False]["step_cycles"]), max(side_by_side[True]["step_cycles"])
    assert asm <= 0.85 * c, (asm, c)


@pytest.mark.avr
def test_second_plant_gets_the_assembly_step_and_equals_the_model():
    pendulum = load_spec("damped_pendulum")
    assert cached_build(pendulum).report["avr_step"].startswith("AVR assembly")
    r = fixed_benchmark(pendulum)
    assert r["mismatches"] == 0 and r["random_cases"] > 0


@pytest.mark.avr
@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_model_assisted_laws_read_their_tables_in_assembly(spec_name):
    """The law with the model's cos (lever arm) or sin and tanh (pendulum), tables in flash
    with linear interpolation: the assembly equals the model on the target and beats avr-gcc's
    code for the C step. The pendulum's needs more registers than the AVR has at some node, so
    values wait in output fields not written yet (spills) and are read back: this covers them.
    The lever arm's product path (kappa_w < 1, which the bench's first two parameter sets run)
    uses the registers of values already stored and reads them back before the two paths join
    (avr_asm `_Emitter.restore`): this covers that."""
    spec = load_spec(spec_name)
    options = ControllerOptions(model_assisted=True)
    build = cached_build(spec, options)
    assert build.report["avr_step"].startswith("AVR assembly")
    if spec_name == "damped_pendulum":
        assert "until it is needed" in build.files["kappa_controller_fixed.c"]   # a spill
    else:   # the product that kappa_w = 1 skips takes stored values' registers, then reads them back
        assert "back in its registers" in build.files["kappa_controller_fixed.c"]
    asm, c = (fixed_benchmark(spec, options, c_step=c_step) for c_step in (False, True))
    assert asm["mismatches"] == 0 and c["mismatches"] == 0 and asm["random_cases"] > 0
    assert max(asm["step_cycles"]) <= 0.85 * max(c["step_cycles"])
