"""One emission of the AVR step: the function around the lowered body, and what it is.

`emit_function` lowers a program once (codegen.fixed.avr_lower) with given saved pairs and
order, wraps the body in the function (the pushes of the saved registers, Y = q and Z = d, the
return value copied or read back, the pops), and runs the clean-up passes of
codegen.fixed.avr_peephole. `AsmStep` is the result: its items (codegen.fixed.avr_ir), the
stores in order, the tables it reads, and the rank the variant search (codegen.fixed.
avr_variants) compares emissions by.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Mapping

from kappa.codegen.fixed.avr_code import SCRATCH, ZERO_OF_PRODUCT, Code
from kappa.codegen.fixed.avr_ir import Directive, Ins, Item, Note, Ptr, render_all
from kappa.codegen.fixed.avr_lower import Lowering
from kappa.codegen.fixed.avr_peephole import (add_to_cleared, compare_with_zero, drop_dead, forward_copies,
                                              path_cycles, peephole, static_cycles, zero_once)
from kappa.codegen.fixed.avr_regs import ALL_PAIRS
from kappa.codegen.fixed.fixed_c import store_ready
from kappa.codegen.fixed.program import FixedProgram


@dataclass(frozen=True)
class Layout:
    """Byte offset and width (bytes) of each field the step reads or writes.

    inputs : (input index, element) -> (base, offset, bytes); base "s", "d" or "in".
    outputs : (output index, element) -> (base, offset, bytes); base "s" or "out".
    The offsets of s, in and out are in kappa_q_t (one struct, from Y); d's from Z.
    """

    inputs: Mapping[tuple[int, int], tuple[str, int, int]]
    outputs: Mapping[tuple[int, int], tuple[str, int, int]]
    returns: tuple[int, int]  # (offset, bytes) of u in kappa_q_t: the return value
    fields: tuple[tuple[str, str, int], ...] = ()  # (C struct, field, offset): checked by the C
    names: Mapping[tuple[str, int], str] = field(default_factory=dict)  # (base, offset) -> "q->out.u"
    signs: Mapping[tuple[int, int], int] = field(default_factory=dict)  # input -> +1 never negative, -1 never positive


def struct_offsets(fields: list[tuple[str, int]]) -> dict[str, tuple[int, int]]:
    """name -> (offset, bytes) of a C struct on the AVR (no padding: every alignment is 1)."""
    out, at = {}, 0
    for name, size in fields:
        out[name] = (at, size)
        at += size
    return out


@dataclass(frozen=True)
class AsmStep:
    """The assembly of a step: its items, the fields it stores (in order), the registers of
    the returned value, and the flash tables it reads (name -> entries)."""

    items: tuple[Item, ...]
    stores: tuple[str, ...]
    name: str = "kappa_step_q"
    result: tuple[int, ...] = (24, 25)
    tables: tuple[tuple[str, tuple[int, ...]], ...] = ()

    @cached_property
    def lines(self) -> tuple[str, ...]:
        """The text of the items (codegen.fixed.avr_ir.render), as the C file holds it."""
        return render_all(self.items)

    @property
    def instructions(self) -> list[Ins]:
        """The instructions alone (no labels, comments or directives)."""
        return [x for x in self.items if isinstance(x, Ins)]

    def path_cycles(self, assume_one: bool = True) -> tuple[int, int]:
        """(shortest, longest) cycles of the function, entry to RET (the call not included), by
        the datasheet; assume_one: the unit factors at 1 (kappa_w = 1, the default tunables)."""
        return path_cycles(self.items, assume_one=assume_one)

    @cached_property
    def rank(self) -> float:
        """What the variants of a step are ranked by: the cycles of its longest path with the
        unit factors at 1 (the worst case at the default tunables, kappa_w = 1), the static
        count of all its instructions (the other paths too) breaking ties. Computed once."""
        return self.path_cycles(assume_one=True)[1] + 1e-4 * static_cycles(self.items)

    def renamed(self, name: str) -> "AsmStep":
        """The same step as the function `name` (its directives renamed)."""
        items = tuple(Directive(x.text.replace(self.name, name)) if isinstance(x, Directive) else x for x in self.items)
        return replace(self, items=items, name=name)

    def c_strings(self) -> list[str]:
        """The lines as C string literals for a top-level __asm__ statement."""
        return [f'"    {line}\\n"' for line in self.lines]


def copy_in_order(dst: list[int], src: list[int]) -> bool:
    """Whether `Code.copy` (byte 0 first) reads every source byte before it overwrites it."""
    written: set[int] = set()
    for d, s in zip(dst, src):
        if s in written:
            return False
        if d != s:
            written.add(d)
    return True


def emit_function(program: FixedProgram, layout: Layout, aliases, name: str, marker: int | None,
                  names: tuple[int, ...] | None, pairs: tuple[int, ...] = ALL_PAIRS,
                  keep_return: bool = False) -> AsmStep:
    """The step lowered once in the program's order with these pairs (avr-gcc ABI: q, d in
    r24, r22; u returned in r24:25, or r22-r25 for 32 bits). marker: GPIOR0 markers after the
    entry and each store (a profile). Raises AsmUnsupported where the program cannot be."""
    lw = Lowering(program, layout, list(layout.outputs), store_ready(program, aliases), marker, names, pairs,
                  keep_return)
    body = zero_once(peephole(lw.body()), ZERO_OF_PRODUCT)
    if marker is not None:
        body = [Ins("ldi", (SCRATCH, marker)), Ins("out", (0x1E, SCRATCH), "marker: entry", tight=True)] + body
    saved = sorted(lw.alloc.regs.saved | {28, 29})
    offset, nbytes = layout.returns
    ret = [24, 25] if nbytes == 2 else [22, 23, 24, 25]
    items: list[Item] = [Directive(f".global {name}"), Directive(f".type {name}, @function"), Directive(f"{name}:")]
    items += [Ins("push", (r,)) for r in saved]
    items += [Ins("movw", (28, 24), "Y = q", tight=True), Ins("movw", (30, 22), "Z = d", tight=True)]
    items += body + [Note()]
    kept = lw.alloc.vals.get(lw.alloc.returned)
    src = kept.regs[:len(ret)] if kept is not None else []
    if src and copy_in_order(ret, src):   # still in registers: a copy, not a read back
        code = Code()
        code.copy(ret, src)
        items += code.items or [Note()]
    else:
        items += [Ins("ldd", (r, Ptr("Y", offset + k))) for k, r in enumerate(ret)]
    last = items[-1]
    items[-1] = last.with_comment("return u", tight=True) if isinstance(last, Ins) else Note("return u", tight=True)
    items += [Ins("pop", (r,)) for r in reversed(saved)] + [Ins("ret"), Directive(f".size {name}, .-{name}")]
    result = tuple(ret)
    items = drop_dead(compare_with_zero(drop_dead(items, result), ZERO_OF_PRODUCT), result)
    items = forward_copies(add_to_cleared(items, result), result)
    return AsmStep(tuple(items), tuple(lw.stores), name, result, tuple(lw.tables.items()))
