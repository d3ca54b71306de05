"""Peephole clean-up of the fixed step's AVR code (codegen.fixed.avr_asm), on its items.

The passes read and rewrite the instructions as data (codegen.fixed.avr_ir: opcode, operands,
the registers and flags each reads and writes, cycles, skips); none of them parses text.

The node-by-node lowering clears r26 (the zero a product sequence uses) and r1 (avr-gcc's zero
register, which MUL overwrites) after every product, since it cannot see what follows. Two
passes over the straight-line code (`peephole`) remove the clears nothing needs; a label,
directive, branch or return ends what a pass assumes. Interrupt handlers do not rely on r1 on
entry (avr-gcc's ISR prologue clears it), and the step returns with r1 cleared.

`zero_once` replaces the clears of r26 by one at the entry when nothing else writes r26.

`drop_dead` then removes, over the whole function, every instruction whose results no path
reads (a liveness pass over the registers and each flag of the status register, `live_after`;
the step's branches all go forward), and `forward_copies` computes a value that is made only to be
copied in the copy's register (the MOV goes). A skip (SBRC, SBRS) makes the next instruction
conditional: the passes and the cycle counts treat it so.

`static_cycles` and `path_cycles` count the result by the datasheet: every instruction once,
or along the shortest and the longest path.
"""

from __future__ import annotations

from typing import Sequence

from kappa.codegen.fixed.avr_ir import FLAGS, OPCODES, Directive, Ins, Item, Label, Note, mask

#: read at the return: avr-gcc's zero register r1, and the result (r24:25 for 16 bits)
ZERO_REGISTER = 1
RESULT_16 = (24, 25)
_S = FLAGS   # any flag of the status register


def _barrier(item: Item) -> bool:
    """A label or directive: straight-line reasoning stops there (a note does not)."""
    return isinstance(item, (Label, Directive))


def _ends_run(ins: Ins) -> bool:
    return ins.kind in ("branch", "jump", "return")


def peephole(items: list[Item]) -> list[Item]:
    """Drop a `clr r26` that finds r26 still zero from the last product, and a `clr r1` whose r1
    is next written by a product before anything reads it (straight-line code only)."""
    out: list[Item] = []
    r26_zero = False
    r26 = 1 << 26
    for item in items:
        if not isinstance(item, Ins):
            if _barrier(item):
                r26_zero = False
            out.append(item)
            continue
        clear = item.op == "clr" and item.args == (26,)
        if clear and r26_zero:
            continue
        if _ends_run(item):
            r26_zero = False
        elif item.writes & r26:
            r26_zero = clear
        out.append(item)
    kept: list[Item] = []
    for k, item in enumerate(out):
        if isinstance(item, Ins) and item.op == "clr" and item.args == (1,) and _clear_unneeded(out, k):
            continue
        kept.append(item)
    return kept


def _clear_unneeded(items: list[Item], k: int) -> bool:
    """Whether the `clr r1` at k is next overwritten by a product, before any read of r1."""
    for later in items[k + 1:]:
        if not isinstance(later, Ins):
            if _barrier(later):
                return False
            continue
        reads_r1 = later.named & (1 << ZERO_REGISTER) or (later.op == "movw" and later.args[1] == 0)   # movw reads r1:r0
        if _ends_run(later) or reads_r1:
            return False
        if later.kind == "multiply":
            return True
    return False


# ------------------------------------------------------------------ dead instructions
def _targets(items: Sequence[Item]) -> list[int]:
    """For each branch or RJMP, the index of the label it lands on (the next of its number);
    -1 elsewhere. Raises ValueError if a branch has no label after it."""
    out = [-1] * len(items)
    pending: dict[int, list[int]] = {}
    for k, item in enumerate(items):
        cls = item.__class__
        if cls is Label:
            for j in pending.pop(item.n, ()):
                out[j] = k
        elif cls is Ins and (item.kind == "branch" or item.kind == "jump"):
            pending.setdefault(item.args[-1], []).append(k)
    for refs in pending.values():
        k = refs[0]
        raise ValueError(f"{items[k]!r} does not branch forward to a local label")
    return out


def _skipped(items: Sequence[Item]) -> list[bool]:
    """For each item, whether it is an instruction right after a skip (SBRC / SBRS): it may
    not run. (A note between them does not count; a label or directive ends the skip.)"""
    out = [False] * len(items)
    skip = False
    for k, item in enumerate(items):
        if isinstance(item, Ins):
            out[k], skip = skip, item.kind == "skip"
        elif isinstance(item, (Label, Directive)):
            skip = False
    return out


def _result_mask(result: tuple[int, ...]) -> int:
    return mask(ZERO_REGISTER, *result)


def drop_dead(items: list[Item], result: tuple[int, ...] = RESULT_16) -> list[Item]:
    """Remove instructions whose every result (registers and flags) is overwritten or never
    read on any path to the return, e.g. the sign byte of a value whose shift did not need
    it; a SUB / SBC whose difference is never read becomes the CP / CPC of its flags. One
    backward pass (`_liveness`). Memory, I/O, stack and control flow stay.
    result: the registers of the returned value (read at `ret`, with r1)."""
    keep, compares, _ = _liveness(items, result, remove=True)
    return [compares.get(k, item) for k, (item, kept) in enumerate(zip(items, keep)) if kept]


def live_after(items: Sequence[Item], result: tuple[int, ...] = RESULT_16) -> list[int]:
    """What some path reads after each item before writing it (masks of registers and flags)."""
    return _liveness(items, result, remove=False)[2]


#: a subtraction whose difference no path reads is the compare that sets the same flags
_COMPARE_OF = {"sub": "cp", "sbc": "cpc"}


def _liveness(items: Sequence[Item], result: tuple[int, ...], remove: bool):
    """The backward liveness pass: the step's branches all go forward (`Nf` to the next `N:`),
    so what is live after an instruction is known when it is reached. remove: drop what no
    path reads, and turn a subtraction only its flags are read of into a compare, as it goes.
    Returns (kept per item, index -> its compare, live after each item)."""
    targets = _targets(items)
    skipped = _skipped(items)
    live_at: dict[int, int] = {}
    at_return = _result_mask(result)
    live = at_return
    keep = [True] * len(items)
    compares: dict[int, Ins] = {}
    after_item = [0] * len(items)
    for k in range(len(items) - 1, -1, -1):
        item = items[k]
        after_item[k] = live
        if item.__class__ is not Ins:
            if item.__class__ is Label:
                live_at[k] = live
            continue
        kind = item.kind
        if kind == "jump":
            live = live_at[targets[k]]
            continue
        if kind == "return":
            live = at_return
            continue
        after = live
        if kind == "branch":
            after |= live_at[targets[k]]
            after_item[k] = after
        reads, writes = item.reads, item.writes
        if skipped[k]:   # may not run: kept, and what it writes may stay live
            live = after | reads
            continue
        if remove and writes and not writes & after and item.removable:
            keep[k] = False
            live = after
            continue
        if remove and item.op in _COMPARE_OF and not after & (1 << item.args[0]):   # only the flags are read
            compares[k] = Ins(_COMPARE_OF[item.op], item.args)
            writes = compares[k].writes
        live = (after & ~writes) | reads
    return keep, compares, after_item


def add_to_cleared(items: list[Item], result: tuple[int, ...] = RESULT_16) -> list[Item]:
    """`clr rA` then `add rA, rB` is `mov rA, rB`, with the carry clear (0 + rB never carries):
    so the next `adc` becomes `add`; where no ADC follows, only if no path reads the flags the
    ADD set. (A work copy's byte below a shifted operand starts as zero.)"""
    live: list[int] | None = None   # computed only if a lone ADD needs it
    out: list[Item] = []
    k = 0
    while k < len(items):
        item, nxt = items[k], items[k + 1] if k + 1 < len(items) else None
        if (isinstance(item, Ins) and item.op == "clr" and isinstance(nxt, Ins) and nxt.op == "add"
                and nxt.args[0] == item.args[0] and nxt.args[1] != item.args[0]):
            after = items[k + 2] if k + 2 < len(items) else None
            if isinstance(after, Ins) and after.op == "adc":
                out += [Ins("mov", nxt.args), Ins("add", after.args)]
                k += 3
                continue
            live = live or live_after(items, result)
            if not live[k + 1] & nxt.writes & _S:
                out.append(Ins("mov", nxt.args))
                k += 2
                continue
        out.append(item)
        k += 1
    return out


#: instructions that take any register r2-r31 where they take one (not those with an immediate,
#: nor MULS / MULSU, nor the pair instructions), and those that take r16-r31 only
_ANY_REGISTER = {"add", "sub", "and", "or", "eor", "adc", "sbc", "lsl", "lsr", "asr", "neg", "com", "inc", "dec",
                 "swap", "rol", "ror", "mov", "clr", "cp", "cpc", "tst", "ldd", "ld", "std", "st", "mul", "push",
                 "pop"}
_HIGH_REGISTER = {"subi", "andi", "ori", "ldi", "sbci", "cpi"}


def forward_copies(items: list[Item], result: tuple[int, ...] = RESULT_16) -> list[Item]:
    """`mov rC, rA` where rA dies: if rA was computed just before from a fresh definition (a
    straight run that neither reads nor writes rC), compute it in rC instead and drop the MOV;
    e.g. a sign byte made in one register and copied into a work copy's. Repeated until none
    is left."""
    while True:
        live = live_after(items, result)
        for k, item in enumerate(items):
            if not isinstance(item, Ins) or item.op != "mov":
                continue
            dst, src = item.args
            if live[k] & (1 << src) or {dst, src} & {0, 1}:
                continue
            start = _fresh_run(items, k, dst, src)
            if start is not None:
                items = items[:start] + [_renamed(x, src, dst) for x in items[start:k]] + items[k + 1:]
                break
        else:
            return items


def _fresh_run(items: list[Item], k: int, dst: int, src: int) -> int | None:
    """The first item of the straight run before k that computes src afresh (its first
    instruction writes src without reading it) and never touches dst; None if there is none
    or src cannot live in dst there."""
    high = dst >= 16
    d, s = 1 << dst, 1 << src
    for j in range(k - 1, -1, -1):
        ins = items[j]
        if not isinstance(ins, Ins):
            if _barrier(ins):   # a label or directive: the run would not be straight
                return None
            continue
        if ins.kind in ("branch", "skip", "jump", "return", "call"):
            return None
        if j > 0 and isinstance(items[j - 1], Ins) and items[j - 1].kind == "skip":   # may not run
            return None
        reads, writes = ins.reads, ins.writes
        touched = reads | writes
        if touched & d or (touched & s and not ins.named & s):   # (a pointer's half, a pair's)
            return None
        if touched & s and ins.op not in _ANY_REGISTER and not (high and ins.op in _HIGH_REGISTER):
            return None
        if writes & s and not reads & s:
            return j
    return None


def _renamed(item: Item, old: int, new: int) -> Item:
    """The item with register operand old replaced by new (its comment kept, at column 24)."""
    if not isinstance(item, Ins) or not item.named & (1 << old):
        return item
    form = OPCODES[item.op].form
    args = tuple(new if k in "rp" and x == old else x for k, x in zip(form, item.args))
    return Ins(item.op, args, item.comment, False, item.not_one)


def compare_with_zero(items: list[Item], zero: int = 26) -> list[Item]:
    """`clr rA` then `cp rA, rB` compares rB with zero: read `zero` instead (a register nothing
    but one clear at the entry writes), so that the clear goes if nothing else reads rA
    (drop_dead after this). Unchanged if `zero` is written anywhere else."""
    z = 1 << zero
    writers = [k for k, x in enumerate(items) if isinstance(x, Ins) and x.kind != "return" and x.writes & z]
    if len(writers) != 1 or (items[writers[0]].op, items[writers[0]].args) != ("clr", (zero,)):
        return items
    out = list(items)
    for k in range(writers[0] + 1, len(items) - 1):
        item, nxt = items[k], items[k + 1]
        if (isinstance(item, Ins) and item.op == "clr" and isinstance(nxt, Ins) and nxt.op == "cp"
                and nxt.args[0] == item.args[0]):
            out[k + 1] = Ins("cp", (zero, nxt.args[1]))
    return out


def zero_once(items: list[Item], reg: int = 26) -> list[Item]:
    """One `clr reg` first instead of every one in items, if nothing else writes reg and no
    instruction reads the flags a removed clear set (the next to touch them writes them)."""
    r = 1 << reg
    clears = [k for k, x in enumerate(items) if isinstance(x, Ins) and x.op == "clr" and x.args == (reg,)]
    for k, item in enumerate(items):
        if isinstance(item, Ins) and item.writes & r and k not in clears:
            return items
    for k in clears:
        flags = items[k].writes & _S   # the flags this clear sets: each written again before any read
        for later in items[k + 1:]:
            if not isinstance(later, Ins):
                if _barrier(later):
                    return items
                continue
            if later.reads & flags:
                return items
            flags &= ~later.writes
            if not flags:
                break
    if not clears:
        return items
    gone = set(clears)
    return [Ins("clr", (reg,))] + [x for k, x in enumerate(items) if k not in gone]


# ------------------------------------------------------------------ cycles
def static_cycles(items: Sequence[Item]) -> int:
    """Every instruction's cycles once, branches not taken: not a path's time, but variants of
    one step differ in straight-line code (moves, loads, pushes), which this ranks."""
    return sum(x.cycles for x in items if isinstance(x, Ins))


def path_cycles(items: Sequence[Item], assume_one: bool = False) -> tuple[int, int]:
    """(shortest, longest) cycles of a path from the first item to the end: a branch takes 2
    cycles taken and 1 not, RJMP 2, a skip 1 or 2 (over a one-word instruction); with
    assume_one, a branch taken only where a unit factor is not 1 (`Ins.not_one`) is not taken.
    The step's branches all go forward (`Nf`), so one backward pass gives both."""
    targets = _targets(items)
    n = len(items)
    short, long_ = [0] * (n + 1), [0] * (n + 1)
    for k in range(n - 1, -1, -1):
        item = items[k]
        if not isinstance(item, Ins):
            short[k], long_[k] = short[k + 1], long_[k + 1]
            continue
        kind = item.kind
        if kind == "jump":
            t = targets[k]
            short[k], long_[k] = item.cycles + short[t], item.cycles + long_[t]
        elif kind == "skip":   # past the next instruction: 2 cycles (it is one word)
            j = next((j for j in range(k + 1, n) if isinstance(items[j], Ins)), n - 1) + 1
            short[k], long_[k] = min(1 + short[k + 1], 2 + short[j]), max(1 + long_[k + 1], 2 + long_[j])
        elif kind == "branch" and not (assume_one and item.not_one):
            t = targets[k]
            short[k], long_[k] = min(1 + short[k + 1], 2 + short[t]), max(1 + long_[k + 1], 2 + long_[t])
        else:
            c = item.cycles
            short[k], long_[k] = c + short[k + 1], c + long_[k + 1]
    return short[0], long_[0]


__all__ = ["RESULT_16", "add_to_cleared", "compare_with_zero", "drop_dead", "forward_copies", "live_after",
           "path_cycles", "peephole", "static_cycles", "zero_once", "Note"]
