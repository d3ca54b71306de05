"""The AVR step's node order (codegen.fixed.avr_schedule), the path cycles the step's variants
are ranked by, the top-byte-aligned state saturation and the trimmed compares.

Whether the reordered step computes the right integers on the target is the bench's business
(test_fixed_asm: zero mismatches against codegen.fixed.int_model); here the order is checked
against its own contract (arguments first, same integers in the model, never a worse rank) and
the cycle counts against the datasheet by hand.
"""

import math

import numpy as np
import pytest

from kappa.codegen.fixed import avr_asm, int_model
from kappa.codegen.fixed.avr_code import Code
from kappa.codegen.fixed.avr_ir import Ins, parse, render_all
from kappa.codegen.fixed.avr_peephole import path_cycles
from kappa.codegen.fixed.avr_schedule import improve_order, reordered
from kappa.codegen.fixed.backend import cached_build, derived_formats, state_aliases, step_layout
from kappa.codegen.fixed.program import aligned_saturation
from support.fixed import model_feed


@pytest.fixture(scope="module")
def build(spec):
    return cached_build(spec)


def test_improve_order_keeps_arguments_first_and_never_ends_worse(build):
    """With a cost the search cannot see through (the summed distance from each value to its
    last user: a stand-in for register pressure), the order it returns is a permutation that
    puts every argument before its users, costs less than the spec's order, and the
    reordered program computes the same integers on 2000 random cases."""
    program = build.design.chosen.program

    def spread(p) -> float:
        last = {}
        for k, n in enumerate(p.nodes):
            for a in n.args:
                last[a] = k
        return float(sum(k - a for a, k in last.items()))

    order = improve_order(program, spread)
    assert sorted(order) == list(range(len(program.nodes)))
    moved = reordered(program, order)
    assert all(a < k for k, n in enumerate(moved.nodes) for a in n.args)
    assert spread(moved) < spread(program)
    feed = model_feed(build, 2000, 5)
    want, _ = int_model.run(program, feed, check_containers=False)
    got, _ = int_model.run(moved, feed, check_containers=False)
    assert want.keys() == got.keys() and all(np.array_equal(want[k], got[k]) for k in want)
    # a cost that no order can lower leaves the order as it was
    assert improve_order(program, lambda p: 1.0) == tuple(range(len(program.nodes)))
    assert improve_order(program, lambda p: math.inf) == tuple(range(len(program.nodes)))


@pytest.mark.slow
def test_the_scheduled_step_ranks_below_the_spec_order(build):
    """emit_step searches the node order after the placements of the saturations: for the lever
    arm the step it keeps has a shorter worst case at the defaults (AsmStep.rank) than the best
    step in the spec's order."""
    design = build.design
    program = design.chosen.program
    layout = step_layout(design, program, derived_formats(design, program))
    aliases = state_aliases(design)
    unscheduled = math.inf
    for late in (False, True):
        ordered, names = avr_asm.early_saturation(program, aliases, late)
        for keep_return in (False, True):
            step, _ = avr_asm.fewest_pairs(ordered, layout, aliases, "kappa_step_q", names, keep_return)
            unscheduled = min(unscheduled, step.rank)
    scheduled = avr_asm.emit_step(program, layout, aliases).rank
    assert scheduled < unscheduled - 1   # at least two cycles shorter


def test_path_cycles_take_each_branch_both_ways_by_the_datasheet():
    """Taken branch and RJMP 2 cycles, a branch not taken 1, LDD 2; a branch taken only where a
    unit factor is not 1 (`Ins.not_one`) is counted not taken with assume_one."""
    lines = ["ldd r18, Y+1",          # 2
             "tst r18",               # 1
             "brmi 1f",               # 1 on, 2 taken
             "add r18, r19",          # 1
             "add r18, r19",          # 1
             "rjmp 2f",               # 2
             "1:",
             "sub r18, r19",          # 1
             "2:",
             "ret"]                   # 4
    through = 2 + 1 + 1 + 1 + 1 + 2 + 4
    taken = 2 + 1 + 2 + 1 + 4
    items = parse(lines)
    assert path_cycles(items) == (min(through, taken), max(through, taken))
    assert path_cycles(items, assume_one=True) == (min(through, taken), max(through, taken))
    rare = items[:2] + [Ins("brmi", items[2].args, not_one=True)] + items[3:]
    assert path_cycles(rare, assume_one=True) == (through, through)
    assert path_cycles(rare) == (min(through, taken), max(through, taken))


def test_aligned_saturation_gives_up_less_than_a_top_byte_step():
    """The lever arm's x3 box +-2.9125 N m in Q5.26: whole top-byte steps are 2^24 LSB = 0.25 N m,
    so the box becomes +-11 steps = +-2.75 N m (5.6 % of the half-width given up); a share too
    small to allow that, or a 16-bit state, keeps the box; an aligned box stays as it is."""
    lo_q, hi_q = math.ceil(-2.9125 * 2**26), math.floor(2.9125 * 2**26)
    a_lo, a_hi = aligned_saturation(lo_q, hi_q, 32, 0.1)
    assert (a_lo, a_hi) == (-11 * 2**24, 11 * 2**24)
    assert 0.05 < (hi_q - a_hi) / ((hi_q - lo_q) / 2) < 0.06
    assert aligned_saturation(lo_q, hi_q, 32, 0.05) == (lo_q, hi_q)
    assert aligned_saturation(lo_q, hi_q, 32, None) == (lo_q, hi_q)
    assert aligned_saturation(-50 * 2**24, 50 * 2**24, 32, 0.1) == (-50 * 2**24, 50 * 2**24)   # x2 at +-25 rad/s
    assert aligned_saturation(-100, 100, 16, 0.1) == (-100, 100)   # 2^8 steps would give up everything


def test_the_default_saturation_boxes_are_aligned_and_inside_the_state_box(build):
    """Each stored state of the default design saturates to whole top-byte steps, inside its
    declared box, giving up at most FixedOptions.saturation_give of the half-width."""
    design = build.design
    program = design.chosen.program
    give = design.fixed.saturation_give
    for e, i in enumerate(design.state_nodes(program)):
        n = program.nodes[i]
        step = 1 << 24
        assert n.lo_q % step == 0 and n.hi_q % step == 0, e
        lo, hi = design.state_ranges[e]
        lo_q, hi_q = math.ceil(lo * 2.0**n.fmt.f), math.floor(hi * 2.0**n.fmt.f)
        assert lo_q <= n.lo_q < n.hi_q <= hi_q
        assert max(n.lo_q - lo_q, hi_q - n.hi_q) <= give * (hi_q - lo_q) / 2


def test_a_compare_with_low_zero_bytes_starts_at_the_first_nonzero_byte():
    """x - 0 never borrows, so for brlt / brge the compare of a 32-bit value with 0x12340000
    is the compare of its upper half (and starts with CPI where the register allows); with
    zero_flag (for breq / brne) every byte is compared."""
    def compared(regs, y, zero_flag=False):
        code = Code()
        code.compare(regs, y, zero_flag)
        return list(render_all(code.items))

    assert compared([18, 19, 20, 21], 0x12340000) == ["cpi r20, 52", "ldi r27, 18", "cpc r21, r27"]
    assert compared([4, 5, 6, 7], 0x12340000) == ["ldi r27, 52", "cp r6, r27", "ldi r27, 18", "cpc r7, r27"]
    assert compared([18, 19, 20, 21], 0x12340000, zero_flag=True) == [
        "cp r18, r1", "cpc r19, r1", "ldi r27, 52", "cpc r20, r27", "ldi r27, 18", "cpc r21, r27"]
