"""The variant search of the AVR step: which of its emissions is kept (codegen.fixed.avr_asm).

The step is emitted for both placements of the saturations (codegen.fixed.avr_schedule.
early_saturation), with and without keeping the returned torque in registers to the end
(`keep_return`: a copy then replaces the read back, but the value holds a pair meanwhile), and
with fewer and fewer of the saved register pairs (each costs a PUSH and a POP per byte,
`fewest_pairs`); the best variant's node order is then searched (codegen.fixed.avr_schedule.
improve_order: the spec's order keeps values in registers longer than they need), and the step
ranked best is kept (`AsmStep.rank`: its worst case at the defaults, then its static count).

`variants` lists every emission the search ranks, for the checks that run each one (the
host-side executor codegen.fixed.avr_exec against the integer model, and simavr).
"""

from __future__ import annotations

import math
from typing import Iterator, Mapping

from kappa.codegen.fixed.avr_code import AsmUnsupported
from kappa.codegen.fixed.avr_regs import ALL_PAIRS, MUL_PAIRS, OTHER_PAIRS
from kappa.codegen.fixed.avr_schedule import early_saturation, improve_order, reordered
from kappa.codegen.fixed.avr_step import AsmStep, Layout, emit_function
from kappa.codegen.fixed.program import FixedProgram

#: the placements of the stored saturations and of the returned value the search tries:
#: (after the argument's last other use, keep the return value in registers)
PLACEMENTS = ((False, False), (True, False), (False, True), (True, True))


def emit_step(program: FixedProgram, layout: Layout,
              aliases: Mapping[tuple[int, int], tuple[int, int]] | None = None,
              name: str = "kappa_step_q", marker: int | None = None) -> AsmStep:
    """The assembly of `name` (avr-gcc ABI: q, d in r24, r22; u returned).

    Every output in layout.outputs is stored as soon as it exists, but not before the last read
    of the input it overwrites (aliases: output -> input, as codegen.fixed.fixed_c.emit).
    marker: write marker, marker + 1, ... to GPIOR0 after the entry and after each store (a
    profile of where the cycles go; host.bench_avr.step_profile).
    Raises AsmUnsupported if the program needs what this back end does not emit.
    """
    best, chosen = _search(program, layout, aliases or {}, name)
    if marker is None:
        return best
    return emit_function(chosen[0], layout, aliases or {}, name, marker, *chosen[1:])


def _search(program: FixedProgram, layout: Layout, aliases, name: str, seen: list | None = None):
    """(best step, (program, names, pairs, keep_return) it was emitted from); seen collects
    (what, step) of every variant ranked on the way (`variants`)."""
    best, chosen, error = None, None, None
    for late, keep_return in PLACEMENTS:
        ordered, names = early_saturation(program, aliases, late)
        try:
            step, pairs = fewest_pairs(ordered, layout, aliases, name, names, keep_return, seen,
                                       f"late={late} keep_return={keep_return}")
        except AsmUnsupported as e:
            error = error or e
            continue
        if best is None or step.rank < best.rank:
            best, chosen = step, (ordered, names, pairs, keep_return)
    if best is None:
        raise error
    # then the chosen variant's node order (codegen.fixed.avr_schedule), searched once with its
    # saved pairs and once with all of them (a move may free a pair, or need one; the two
    # searches end in different local optima), each followed by its saved pairs again
    ordered, names, pairs, keep_return = chosen
    for search_pairs in dict.fromkeys((pairs, ALL_PAIRS)):
        order = improve_order(ordered, ranked_with(layout, aliases, name, search_pairs, keep_return))
        moved, moved_names = reordered(ordered, order), tuple(names[k] for k in order)
        step, moved_pairs = fewest_pairs(moved, layout, aliases, name, moved_names, keep_return, seen,
                                         f"order searched with {len(search_pairs)} pairs, keep_return={keep_return}")
        if step.rank < best.rank:
            best, chosen = step, (moved, moved_names, moved_pairs, keep_return)
    return best, chosen


def variants(program: FixedProgram, layout: Layout,
             aliases: Mapping[tuple[int, int], tuple[int, int]] | None = None,
             name: str = "kappa_step_q") -> Iterator[tuple[str, AsmStep]]:
    """(what, step) of every variant `emit_step` ranks: each placement with each number of
    saved pairs it can be emitted with, and the searched orders with theirs (not the trial
    orders inside the order search, which rank the same code in other orders); the step
    `emit_step` keeps is among them."""
    seen: list[tuple[str, AsmStep]] = []
    _search(program, layout, aliases or {}, name, seen)
    return iter(seen)


def ranked_with(layout: Layout, aliases, name: str, pairs: tuple[int, ...], keep_return: bool):
    """program -> rank of its step emitted with these pairs (math.inf where it cannot be)."""
    def cycles(program: FixedProgram) -> float:
        try:
            return emit_function(program, layout, aliases, name, None, None, pairs, keep_return).rank
        except AsmUnsupported:
            return math.inf
    return cycles


def fewest_pairs(program: FixedProgram, layout: Layout, aliases, name: str, names: tuple[int, ...],
                 keep_return: bool, seen: list | None = None, what: str = "") -> tuple[AsmStep, tuple[int, ...]]:
    """The step emitted with fewer and fewer saved register pairs (a saved pair costs a PUSH and
    a POP per byte, a spill its loads and stores): the one with the fewest cycles, and its pairs.
    Raises AsmUnsupported if not even all pairs suffice."""
    best = None
    for k in range(len(OTHER_PAIRS)):
        pairs = MUL_PAIRS + OTHER_PAIRS[:len(OTHER_PAIRS) - k]
        try:
            step = emit_function(program, layout, aliases, name, None, names, pairs, keep_return)
        except AsmUnsupported:
            if best is None:
                raise
            break
        if seen is not None:
            seen.append((f"{what}, {len(pairs)} pairs", step))
        if best is None or step.rank < best[0].rank:
            best = (step, pairs)
    return best
