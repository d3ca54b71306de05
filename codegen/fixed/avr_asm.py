"""The fixed-point step as AVR assembly: `kappa_step_q` for the ATmega328P, from the same program.

avr-gcc compiles the generated C step (codegen.fixed.fixed_c) to about 1000 cycles: with a
dozen 32-bit values live it runs out of registers, spills to the stack and rebuilds addresses.
`emit_step(program, layout, aliases)` lowers the same `FixedProgram` straight to AVR
instructions, node by node, with the integer semantics of codegen.fixed.program (the C and this
assembly compute the same integers; the bench compares the AVR's results with
codegen.fixed.int_model bit for bit). What it does differently from the compiler:

- byte shifts are register renaming (x >> 16 is the upper two registers of x, no code);
- a value stays in registers from its definition to its last use, where its registers become
  the node's scratch; under pressure a value already stored to the output struct leaves the
  registers and is read back when needed, and failing that a value waits in a field of out or
  s that is free meanwhile (an output not written yet, a state field read for the last time);
- every field is one LDD/STD from Y (kappa_q_t: state, inputs and outputs) or Z (d);
- a clamp first compares the top byte alone, which decides it for values far from the bounds;
  against a bound of proven sign (u_lo <= 0 <= u_hi) the value's sign decides one side, and
  only the other loads the bound (`bound_after_sign_test`); fmax(x, lo) then fmin(., hi) with
  lo <= 0 <= hi (the innovation limit, the torque clamp) is one sign test, after which x is
  compared with one bound only (`clamp_pair`);
- the products are the MUL/MULS/MULSU sequences of codegen.fixed.primitives, with their
  operands copied into r16-r23 only when they are not there; a 32 x 16 product whose wide
  factor is proven to fit 24 bits (`FNode.fits24`) multiplies that factor's third byte alone
  (M8X16_SEQUENCE: 6 MUL instructions instead of 8);
- the exactly-1 test of a product's factor (kappa_w, which the setter caps at 1) reads its
  top byte from d through the scratch register, holding no pair across the two paths; the
  bypass shifts the other factor in its own registers when nothing reads it after; the
  product path (not the defaults') may take the registers of values already stored and reads
  them back before the paths join (`restore`), so the registers the bypass needs decide how
  many are saved;
- a stored state's saturation runs right after its argument or after the argument's last
  other use (`early_saturation`), while the argument is still in registers, and makes no copy
  of it: inside the box it stores the argument's registers, outside it the bound's bytes
  (`saturated_store`); one unsigned compare of the top byte decides "inside", and where the
  bounds are whole steps of the top byte (codegen.fixed.program.aligned_saturation) no other
  byte is compared; bounds that differ in the top byte alone are one store, the argument's
  sign bit picking the top byte (SBRC);
- a compare with an integer skips its low zero bytes (x - 0 never borrows); rounding to
  nearest before a shift by whole bytes adds the dropped byte's bit 7 (LSL, then ADC r1);
- what no path reads is removed at the end (codegen.fixed.avr_peephole.drop_dead), e.g. a
  sign byte made for a shift that did not need it, and a value computed only to be copied is
  computed in the copy's register (`forward_copies`);
- the step is emitted for both placements of the saturations, with and without keeping the
  returned torque in registers to the end (`keep_return`: a copy then replaces the read back,
  but the value holds a pair meanwhile), and with fewer and fewer of the saved register pairs
  (each costs a PUSH and a POP per byte); the best variant's node order is then searched
  (codegen.fixed.avr_schedule: the spec's order keeps values in registers longer than they
  need), and the step ranked best is kept (`AsmStep.rank`: its worst case at the defaults, by
  codegen.fixed.avr_peephole.path_cycles, then its static count).

The code is instructions as data (codegen.fixed.avr_ir), and the work is split by job:
codegen.fixed.avr_lower lowers each node kind (avr_products the products, the exactly-1
bypass and the tables), codegen.fixed.avr_regs allocates the registers, codegen.fixed.avr_code
emits the fixed sequences, codegen.fixed.avr_peephole cleans up and counts cycles,
codegen.fixed.avr_step wraps one emission in the function and codegen.fixed.avr_variants runs
the variant search. codegen.fixed.avr_exec runs the result on the host (every variant against
codegen.fixed.int_model, anywhere); simavr stays the check on the real chip's model.

It handles the node kinds a step of ESO + law + clamp needs (state, in, const, add, sub, fmin,
fmax, mul with its three products and the exactly-1 bypass, scale, neg, sat, and sin, cos and
tanh by their tables in flash) and raises `AsmUnsupported` for anything else (division, |x|,
more live values than the registers hold); the generator then keeps the C step on the AVR too
and says why.

Registers (avr-gcc ABI: r18-r27, r30, r31 may be clobbered; r2-r17, r28, r29 are saved here;
r1 is zero where an instruction reads it):

    Y (r28:29) = q (kappa_q_t: state, inputs and outputs, every field at Y+k)
    Z (r30:31) = d (derived constants)
    r26: zero for the products (r1 holds their high byte), cleared once at the entry
    r27: scratch of immediates    r0, r1: products
    values: register pairs r2:3 ... r24:25; MUL/MULS/MULSU read r16-r23
"""

from __future__ import annotations

from kappa.codegen.fixed.avr_code import AsmUnsupported
from kappa.codegen.fixed.avr_ir import NOT_ONE
from kappa.codegen.fixed.avr_lower import SUPPORTED
from kappa.codegen.fixed.avr_products import ROOM_BEFORE_UNIT
from kappa.codegen.fixed.avr_regs import ALL_PAIRS, MUL_PAIRS, OTHER_PAIRS
from kappa.codegen.fixed.avr_schedule import early_saturation
from kappa.codegen.fixed.avr_step import AsmStep, Layout, copy_in_order, emit_function, struct_offsets
from kappa.codegen.fixed.avr_variants import emit_step, fewest_pairs, variants

__all__ = ["ALL_PAIRS", "AsmStep", "AsmUnsupported", "Layout", "MUL_PAIRS", "NOT_ONE", "OTHER_PAIRS",
           "ROOM_BEFORE_UNIT", "SUPPORTED", "copy_in_order", "early_saturation", "emit_function", "emit_step",
           "fewest_pairs", "struct_offsets", "variants"]
