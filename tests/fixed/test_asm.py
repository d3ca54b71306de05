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
from kappa.codegen.fixed.avr_ir import Ins, Note, Ptr, parse, render_all
from kappa.codegen.fixed.avr_peephole import (add_to_cleared, compare_with_zero, drop_dead, forward_copies, path_cycles,
                                              peephole, static_cycles, zero_once)
from kappa.host.bench_avr import fixed_benchmark
from kappa.host.bench_cases import CHECKS, RANDOM_CASES, SIGNALS, check_cases, parameter_sets
from kappa.codegen.fixed.backend import assembly_step, cached_build, derived_formats, state_aliases, step_layout
from kappa.codegen.fixed.program import FNode
from kappa.codegen.specs import load_spec
from support.fixed import model_feed



@pytest.fixture(scope="module")
def build(spec):
    return cached_build(spec)


@pytest.fixture(scope="module")
def step(build) -> avr_asm.AsmStep:
    """The assembly step of the build's design (the one its C file holds)."""
    design = build.design
    program = design.chosen.program
    return assembly_step(design, step_layout(design, program, derived_formats(design, program)))[0]


def passed(f, lines: list[str], *args) -> list[str]:
    """A pass over hand-written lines: read into instructions, run, printed again."""
    return list(render_all(f(parse(lines), *args)))


@pytest.mark.slow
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


@pytest.mark.slow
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
    out = passed(peephole, lines)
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
    assert passed(zero_once, lines) == ["clr r26"] + [x for x in lines if x != "clr r26"]
    assert passed(zero_once, lines + ["movw r26, r30"]) == lines + ["movw r26, r30"]
    assert passed(zero_once, ["clr r26", "adc r4, r1"]) == ["clr r26", "adc r4, r1"]
    assert passed(zero_once, ["clr r26", "2:", "mul r16, r18"]) == ["clr r26", "2:", "mul r16, r18"]   # flags unknown there
    assert passed(zero_once, ["mul r16, r18"]) == ["mul r16, r18"]   # no product zero: no clear added


def test_static_cycles_count_each_instruction_once_by_the_datasheet():
    """ATmega328P datasheet, instruction set summary: LDD/STD/MUL/PUSH/POP/ADIW/RJMP 2, LPM 3,
    RET 4, the rest 1; a branch 1 (not taken). Labels, comments and directives are free."""
    lines = ["push r2", "ldd r18, Y+3", "mul r18, r19", "add r2, r0", "adiw r26, 2", "brne 1f", "rjmp 2f",
             "1:", "lpm r0, Z+", "std Z+1, r2", "2:", "; a comment", ".size f, .-f", "pop r2", "ret"]
    assert static_cycles(parse(lines)) == 2 + 2 + 2 + 1 + 2 + 1 + 2 + 3 + 2 + 2 + 4


@pytest.mark.slow
def test_default_step_reads_every_field_from_y_or_z_and_clears_r26_once(build, step):
    """kappa_q_t puts the state, inputs and outputs behind one pointer: no X address is set up,
    r26 is the products' zero from the entry, the torque clamp tests the torque's sign before
    it loads a bound, and the exactly-1 test of kappa_w reads one byte."""
    code = step.instructions
    assert not [x for x in code if any(isinstance(a, Ptr) and a.base == "X" for a in x.args)]
    assert not [x for x in code if x.writes & (1 << 26) and not (x.op, x.args) == ("clr", (26,))]   # X never set up
    assert [x for x in code if x.op == "clr" and x.args == (26,)] == [Ins("clr", (26,))]
    program = build.design.chosen.program
    sign_tests = [x for node, body in node_sections(step).items() if program.nodes[node].kind in ("fmax", "fmin")
                  for x in body if x.op in ("brpl", "brmi")]
    assert len(sign_tests) == 2
    kappa_w = [x for x in code if x.op == "ldd" and x.args[0] == 27 and x.args[1].base == "Z"]
    assert len(kappa_w) == 1 and [x for x in code if x.not_one] == [code[code.index(kappa_w[0]) + 2]]


def test_the_return_copy_reads_each_byte_before_it_overwrites_it():
    """The returned value kept in registers is copied to r22-r25 byte 0 first (movw where
    pairs align); a byte that an earlier move overwrites falls back to the read back."""
    assert avr_asm.copy_in_order([22, 23, 24, 25], [24, 25, 14, 15])   # movw r22, r24 first
    assert avr_asm.copy_in_order([24, 25], [24, 25])
    assert not avr_asm.copy_in_order([24, 25], [23, 24])   # mov r24, r23 would lose r24
    assert not avr_asm.copy_in_order([24, 25], [25, 24])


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
    out = passed(drop_dead, lines)
    assert out == ["ldi r18, 5", "st X+, r18", "lsl r22", "rol r23", "std Y+1, r23", "mov r16, r2",
                   "cp r4, r1", "brge 1f", "mov r16, r3", "1:", "std Y+0, r16", "mov r17, r5",
                   "rjmp 2f", "2:", "mov r24, r17", "clr r25", "ret"]
    # without the store after the label, r16's first value is read on neither path: it goes
    assert passed(drop_dead, ["mov r16, r2", "cp r4, r1", "brge 1f", "mov r16, r3", "1:", "ret"]) == \
        ["cp r4, r1", "brge 1f", "1:", "ret"]
    assert passed(drop_dead, ["mov r16, r2", "swap r3", "ret"]) == ["ret"]
    # an instruction outside the table cannot be read in (nor built): no pass meets one
    with pytest.raises(ValueError, match="not an opcode"):
        parse(["mov r16, r2", "fmul r16, r17", "ret"])
    # the returned registers are read at the return: r22:23 only for a 32-bit result
    loads = ["ld r22, X+", "ld r23, X", "ret"]
    assert passed(drop_dead, loads) == ["ret"] and passed(drop_dead, loads, (22, 23, 24, 25)) == loads
    with pytest.raises(ValueError, match="does not branch forward"):   # the passes assume it
        drop_dead(parse(["1:", "cp r4, r1", "brge 1b", "ret"]))


def test_a_borrow_only_subtraction_becomes_a_compare_with_the_zero():
    """The low byte of 0 - x that only lends its borrow to the next byte: the SUB whose
    difference nothing reads becomes CP (same flags), CP of a just-cleared register compares
    with r26 (zero from the entry on), and the clear goes; with another writer of r26, or a
    difference that is read, everything stays."""
    lines = ["clr r26", "ldd r18, Y+0", "ldd r19, Y+1", "clr r22", "sub r22, r18", "sbc r23, r19",
             "adc r23, r26", "std Y+2, r23", "ret"]   # r26 read as a product sequence reads it
    def both(lines):
        return passed(lambda items: drop_dead(compare_with_zero(drop_dead(items))), lines)

    out = both(lines)
    assert out == ["clr r26", "ldd r18, Y+0", "ldd r19, Y+1", "cp r26, r18", "sbc r23, r19", "adc r23, r26",
                   "std Y+2, r23", "ret"]
    items = parse(lines)
    drop_dead(compare_with_zero(drop_dead(items)))
    assert items[4] == Ins("sub", (22, 18))   # the input is not changed
    read = lines[:7] + ["std Y+3, r22"] + lines[7:]
    assert both(read) == read
    written = lines[:7] + ["mov r26, r23", "std Y+4, r26"] + lines[7:]   # r26 no longer only zero
    assert both(written) == (written[:4] + ["cp r22, r18"] + written[5:])


def test_a_copy_of_a_dying_register_is_computed_in_it():
    """forward_copies: `mov rC, rA` where rA dies, after a straight run that makes rA afresh and
    never touches rC: the run computes in rC instead and the MOV goes (one cycle). It stays
    where rC is read in the run, rA is read after the MOV, a label is in the run, an instruction
    of the run cannot take rC (LDI into r2-r15), reads rA as a pointer's half, or the run's first
    write may be skipped."""
    run = ["mov r14, r25", "lsl r14", "sbc r14, r14            ; 0xFF if negative", "movw r12, r24",
           "mov r18, r14", "rol r18", "std Y+0, r18", "ret"]
    out = forward_copies(parse(run))
    assert [(x.op, x.args) for x in out] == [(x.op, x.args) for x in parse(
        ["mov r18, r25", "lsl r18", "sbc r18, r18", "movw r12, r24", "rol r18", "std Y+0, r18", "ret"])]
    assert out[2].comment == "0xFF if negative"   # a renamed instruction keeps its comment
    kept = [run[:4] + ["add r12, r18"] + run[4:],            # r18 read before the copy
            run[:5] + ["std Y+1, r14"] + run[5:],            # r14 read after it
            run[:1] + ["1:"] + run[1:],                      # not one straight run
            ["ldi r20, 3", "add r20, r2", "mov r8, r20", "std Y+0, r8", "ret"],   # no LDI r8
            ["ldi r20, 3", "sbrc r2, 7", "ldi r20, 4", "mov r16, r20", "std Y+0, r16", "ret"],
            ["ldi r30, 4", "ldd r20, Z+1", "mov r18, r30", "std Y+0, r18", "std Y+1, r20", "ret"]]   # Z reads r30
    for lines in kept:
        assert passed(forward_copies, lines) == lines, lines
    assert passed(forward_copies, ["ldi r20, 3", "add r20, r2", "mov r16, r20", "std Y+0, r16", "ret"]) == \
        ["ldi r16, 3", "add r16, r2", "std Y+0, r16", "ret"]


def test_an_addition_to_a_cleared_byte_is_a_copy():
    """add_to_cleared: `clr rA; add rA, rB` is `mov rA, rB` and leaves no carry, so the next
    ADC is an ADD (one cycle less); without an ADC after it, only where no path reads the
    ADD's flags."""
    lines = ["clr r13", "add r13, r14", "adc r24, r15", "adc r25, r22", "std Y+4, r13", "ret"]
    assert passed(add_to_cleared, lines) == ["mov r13, r14", "add r24, r15", "adc r25, r22", "std Y+4, r13", "ret"]
    alone = ["clr r13", "add r13, r14", "std Y+4, r13"]
    assert passed(add_to_cleared, alone + ["ret"]) == ["mov r13, r14", "std Y+4, r13", "ret"]
    flags = alone + ["breq 1f", "std Y+5, r1", "1:", "ret"]   # the Z flag of the sum is read
    assert passed(add_to_cleared, flags) == flags
    assert passed(add_to_cleared, ["clr r13", "add r13, r13", "ret"]) == ["clr r13", "add r13, r13", "ret"]


def test_a_skipped_instruction_may_not_run():
    """SBRC / SBRS: the next instruction (one word here) runs or not, so what it writes does not
    end what was there before, and it stays. The skip takes 1 cycle and the next instruction's,
    or 2 (datasheet)."""
    lines = ["ldi r27, 11", "sbrc r9, 7", "ldi r27, 245", "std Y+11, r27", "ret"]
    assert passed(drop_dead, lines) == lines
    assert passed(drop_dead, lines[:1] + lines[2:]) == lines[2:]   # without the skip the first LDI is dead
    assert path_cycles(parse(lines)) == (1 + 2 + 2 + 4, 1 + 2 + 2 + 4)
    assert path_cycles(parse(["sbrc r9, 7", "lpm r0, Z", "ret"])) == (2 + 4, 1 + 3 + 4)


@pytest.mark.slow
def test_rounding_to_nearest_at_a_byte_lends_bit_7_as_the_carry(build, step):
    """A value rounded to nearest and narrowed by whole bytes (rd - xh2 into Q6.9): of x +
    2^(8k - 1) the byte that falls off only lends its bit 7, so LSL puts that in the carry and
    ADC r1 adds it to the kept bytes; no immediate is loaded (3 cycles for two bytes, not 4)."""
    program = build.design.chosen.program
    rounded = [i for i, n in enumerate(program.nodes)
               if n.kind in ("add", "sub") and n.rounding == "nearest" and n.post < 0 and n.post % 8 == 0]
    assert rounded
    sections = node_sections(step)
    for i in rounded:
        body = sections[i]
        k = next(k for k, x in enumerate(body) if x.op == "lsl")
        kept = program.nodes[i].fmt.w // 8
        assert [(x.op, x.args[1]) for x in body[k + 1:k + 1 + kept]] == [("adc", 1)] * kept, body
        assert not [x for x in body if x.op == "ldi"], body


@pytest.mark.slow
def test_the_unit_bypass_shifts_its_dying_operand_in_place(step):
    """kappa_w = 1 skips its product: u_unc, which nothing reads after it, is shifted in its own
    registers and its kept bytes copied to the result's; the byte that falls off is never
    copied (the scratch register r27 is not used on that path)."""
    code = step.instructions
    start = next(k for k, x in enumerate(code) if x.not_one)
    end = next(k for k in range(start, len(code)) if code[k].op == "rjmp")
    bypass = code[start + 1:end]
    assert bypass and not [x for x in bypass if (x.reads | x.writes) & (1 << 27)], bypass
    moves = [x for x in bypass if x.op == "mov"]
    assert len(moves) == 4, bypass   # the sign byte's, and three kept bytes


@pytest.mark.slow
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


def node_sections(step: avr_asm.AsmStep) -> dict[int, list[Ins]]:
    """The step's instructions by node: node (its position in the design's program) -> the
    instructions from the note that opens its code (`Note.node`) to the next one."""
    sections, current = {}, None
    for item in step.items:
        if isinstance(item, Note) and item.event == "node":
            current = item.node
            sections[current] = []
        elif current is not None and isinstance(item, Ins):
            sections[current].append(item)
    return sections


@pytest.mark.slow
def test_stored_saturations_copy_nothing_and_the_bench_reaches_both_bounds(build, step):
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
    sats = {node: body for node, body in node_sections(step).items() if program.nodes[node].kind == "sat"}
    assert len(sats) == 3
    for node, body in sats.items():
        assert [x for x in body if x.op in ("mov", "movw")] == [body[0]], node
        assert (body[0].op, body[0].args[0], body[1].op, body[1].args[0]) == ("mov", 27, "subi", 27), node
        assert not [x for x in body if x.op in ("cp", "cpc")], node
        assert sum(x.op == "std" for x in body) == 2 * 4, node   # the argument, the bound
        top = body[0].args[1]
        assert [(x.op, x.args) for x in body if x.op == "sbrc"] == [("sbrc", (top, 7))], node
    values = check_case_values(build)
    for i in design.state_nodes(program):
        n, v = program.nodes[i], values[i]
        assert np.any(v == n.lo_q) and np.any(v == n.hi_q) and np.any((v > n.lo_q) & (v < n.hi_q)), i


@pytest.mark.slow
def test_clamps_test_one_sign_and_the_bench_reaches_both_bounds(build, step):
    """fmax(x, lo) then fmin(., hi) with lo <= 0 <= hi (the innovation limit, the torque
    clamp): one sign test of x, and each path compares x with one bound only; the bench's
    check cases take both clamps to both bounds and inside (int_model at the defaults)."""
    design = build.design
    program = design.chosen.program
    pairs = [(i, k) for k, m in enumerate(program.nodes) if m.kind == "fmin"
             for i in m.args if program.nodes[i].kind == "fmax"]
    assert len(pairs) == 2
    sections = node_sections(step)
    for i, k in pairs:
        body = sections[i]
        assert sum(x.op == "tst" for x in body) == 1 and sum(x.op == "brmi" for x in body) == 1
    assert not [x for x in step.instructions if x.op == "brpl"]
    values = check_case_values(build)
    for i, k in pairs:
        n, m = program.nodes[i], program.nodes[k]
        a = next(j for j, x in enumerate(n.args) if program.nodes[x].kind in ("const", "in"))   # lo
        b = 1 - m.args.index(i)   # hi
        lo = int_model.sh(values[n.args[a]], n.align[a])
        hi = int_model.sh(int_model.sh(values[m.args[b]], m.align[b]), m.post, m.rounding)
        inside = (values[i] > lo) & (int_model.sh(values[i], m.post, m.rounding) < hi)
        assert np.any(values[i] == lo) and np.any(values[k] == hi) and np.any(inside), (i, k)


@pytest.mark.slow
def test_a_24_bit_factor_multiplies_its_top_byte_alone(build, step):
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
    sections = node_sections(step)
    products = sorted(sum(x.kind == "multiply" for x in body) for node, body in sections.items()
                      if (program.nodes[node].kind, program.nodes[node].prim) == ("mul", "m32x16"))
    assert products == [6, 8]
    # the third byte is multiplied where it is (no copy into r16-r23), and the sum with the
    # product works in the product's registers (its other operand, xh2, is read again later)
    body = sections[i]
    assert not [x for x in body if x.kind == "move" and x.op != "ldi" and 16 <= x.args[0] <= 23], body
    total = next(k for k, m in enumerate(program.nodes) if m.kind == "add" and i in m.args)
    assert not [x for x in sections[total] if x.op == "movw"], sections[total]
    third = check_case_values(build)[program.nodes[i].args[0]] >> 16
    assert np.any(third >= 1) and np.any(third <= -2)


@pytest.mark.slow
def test_spills_and_restores_are_where_the_registers_run_out():
    """The pendulum's model-assisted law needs more registers than the AVR has at some node,
    so values wait in output fields not written yet (spills) and are read back; the lever
    arm's model-assisted product path (kappa_w < 1) uses the registers of values already
    stored and reads them back before the two paths join (avr_regs, `restore`). Whether those
    paths compute the right integers: tests/fixed/test_avr_variants.py (executor) and the
    bench on simavr below."""
    options = ControllerOptions(model_assisted=True)
    for name, event in (("damped_pendulum", "spill"), ("lever_arm", "restore")):
        design = cached_build(load_spec(name), options).design
        program = design.chosen.program
        step = assembly_step(design, step_layout(design, program, derived_formats(design, program)))[0]
        assert [x for x in step.items if isinstance(x, Note) and x.event == event], name


@pytest.fixture(scope="module")
def side_by_side(spec):
    return {c: fixed_benchmark(spec, c_step=c) for c in (False, True)}


@pytest.mark.avr
@pytest.mark.slow
def test_assembly_and_c_steps_equal_the_model_on_the_target(side_by_side, spec):
    n_sets = len(parameter_sets(spec))
    for c_step, r in side_by_side.items():
        assert r["random_cases"] == n_sets * RANDOM_CASES
        assert r["compared_values"] >= 8 * n_sets * RANDOM_CASES
        assert r["mismatches"] == 0, f"{'C' if c_step else 'assembly'} step differs from the model"


@pytest.mark.avr
@pytest.mark.slow
def test_assembly_step_takes_at_most_85_percent_of_the_c_step(side_by_side):
    """Exact cycles on the same inputs (982 for avr-gcc's code, 600 for the assembly when this
    was written)."""
    asm, c = max(side_by_side[False]["step_cycles"]), max(side_by_side[True]["step_cycles"])
    assert asm <= 0.85 * c, (asm, c)


@pytest.mark.avr
@pytest.mark.slow
def test_second_plant_gets_the_assembly_step_and_equals_the_model():
    pendulum = load_spec("damped_pendulum")
    assert cached_build(pendulum).report["avr_step"].startswith("AVR assembly")
    r = fixed_benchmark(pendulum)
    assert r["mismatches"] == 0 and r["random_cases"] > 0


@pytest.mark.avr
@pytest.mark.slow
@pytest.mark.parametrize("spec_name", ["lever_arm", "damped_pendulum"])
def test_model_assisted_laws_read_their_tables_in_assembly(spec_name):
    """The law with the model's cos (lever arm) or sin and tanh (pendulum), tables in flash
    with linear interpolation: the assembly equals the model on the target and beats avr-gcc's
    code for the C step. The pendulum's needs more registers than the AVR has at some node, so
    values wait in output fields not written yet (spills) and are read back: this covers them.
    The lever arm's product path (kappa_w < 1, which the bench's first two parameter sets run)
    uses the registers of values already stored and reads them back before the two paths join
    (avr_products `restore`): this covers that."""
    spec = load_spec(spec_name)
    options = ControllerOptions(model_assisted=True)
    build = cached_build(spec, options)
    assert build.report["avr_step"].startswith("AVR assembly")   # (spills, restores: see above)
    asm, c = (fixed_benchmark(spec, options, c_step=c_step) for c_step in (False, True))
    assert asm["mismatches"] == 0 and c["mismatches"] == 0 and asm["random_cases"] > 0
    assert max(asm["step_cycles"]) <= 0.85 * max(c["step_cycles"])
