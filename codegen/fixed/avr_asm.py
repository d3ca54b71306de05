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

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Mapping

from kappa.codegen.fixed.avr_peephole import (add_to_cleared, compare_with_zero, drop_dead, forward_copies, path_cycles,
                                       peephole, static_cycles, zero_once)
from kappa.codegen.fixed.avr_schedule import improve_order, reordered
from kappa.codegen.fixed.fixed_c import headroom, last_reads, store_ready
from kappa.codegen.fixed.primitives import M8X16_SEQUENCE, M16_SEQUENCE, MUS_SEQUENCE, render_sequence
from kappa.codegen.fixed.program import FixedProgram, FNode, operand_bits

ZERO = 1  # r1 reads as 0 outside the product sequences
ZERO_OF_PRODUCT = 26  # r26: the zero a product sequence uses while r1 holds its high byte
SCRATCH = 27  # r27: immediates (LDI needs r16-r31)
NOT_ONE = "the factor is not exactly 1"  # the comment of the branch a unit factor (kappa_w = 1) skips
MUL_PAIRS = (22, 18, 20, 16)
OTHER_PAIRS = (24, 14, 12, 10, 8, 6, 4, 2)
#: free pairs made before the two paths of a unit factor (nothing moves on the bypass): the
#: 32-bit result's two and one for the bypass's shift; the product path makes its own room
#: (`_Emitter.restore`). Four, with values moved out of r16-r23 beforehand (before `restore`),
#: measured 3 cycles more for the lever arm.
ROOM_BEFORE_UNIT = 3
SUPPORTED = ("state", "in", "const", "add", "sub", "fmin", "fmax", "mul", "scale", "neg", "sat", "sin", "cos",
             "tanh")


class AsmUnsupported(Exception):
    """The program needs something this back end does not emit (the C step is used instead)."""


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


@dataclass(frozen=True)
class AsmStep:
    """The assembly of a step and the fields it stores, in order."""

    lines: tuple[str, ...]
    stores: tuple[str, ...]

    @cached_property
    def rank(self) -> float:
        """What the variants of a step are ranked by: the cycles of its longest path with the
        unit factors at 1 (the worst case at the default tunables, kappa_w = 1), the static
        count of all its instructions (the other paths too) breaking ties. Computed once."""
        return path_cycles(list(self.lines), never=NOT_ONE)[1] + 1e-4 * static_cycles(self.lines)

    def c_strings(self) -> list[str]:
        """The lines as C string literals for a top-level __asm__ statement."""
        return [f'"    {line}\\n"' for line in self.lines]


def struct_offsets(fields: list[tuple[str, int]]) -> dict[str, tuple[int, int]]:
    """name -> (offset, bytes) of a C struct on the AVR (no padding: every alignment is 1)."""
    out, at = {}, 0
    for name, size in fields:
        out[name] = (at, size)
        at += size
    return out


@dataclass
class _Value:
    """A node's value: the register of each byte (ZERO for a zero byte) and what it owns."""

    regs: list[int]
    pairs: list[int] = field(default_factory=list)
    home: tuple[str, int] | None = None  # where a stored copy lives (base, offset)


@dataclass(frozen=True)
class _Memory:
    """A 32-bit product operand left in memory: each half is loaded when it is staged."""

    base: str
    offset: int

    def __getitem__(self, k: slice) -> "_Memory":
        return _Memory(self.base, self.offset + (k.start or 0))


class _Registers:
    """Register pairs: which are free, which saved registers the step used."""

    def __init__(self, pairs=MUL_PAIRS + OTHER_PAIRS) -> None:
        self.free = set(pairs)
        self.saved: set[int] = set()

    def take(self, mul: bool = False) -> int | None:
        """A free pair (in r16-r23 if mul): first one that costs no new PUSH and POP (already
        saved, or call-clobbered), and for a value rather one outside r16-r23, which product
        operands need."""
        order = MUL_PAIRS if mul else OTHER_PAIRS + MUL_PAIRS
        free = [p for p in order if p in self.free]
        if not free:
            return None
        p = min(free, key=lambda q: (q < 18 and q not in self.saved, not mul and q in MUL_PAIRS))
        self.free.discard(p)
        if p < 18:
            self.saved |= {p, p + 1}
        return p

    def take_other(self) -> int | None:
        """A free pair outside r16-r23 (where a value moves to make room for a product)."""
        free = [p for p in OTHER_PAIRS if p in self.free]
        if not free:
            return None
        p = min(free, key=lambda q: q not in self.saved)
        self.free.discard(p)
        self.saved |= {p, p + 1}
        return p

    def give(self, pairs) -> None:
        for p in pairs:
            assert p not in self.free
            self.free.add(p)


def _bytes(x: int, n: int) -> list[int]:
    return [(x >> (8 * k)) & 0xFF for k in range(n)]


class _Emitter:
    def __init__(self, program: FixedProgram, layout: Layout, order: list[tuple[int, int]],
                 ready: Mapping[tuple[int, int], int], marker: int | None = None,
                 names: tuple[int, ...] | None = None, pairs: tuple[int, ...] = MUL_PAIRS + OTHER_PAIRS,
                 keep_return: bool = False) -> None:
        self.p = program
        self.names = names or tuple(range(len(program.nodes)))  # node -> k of its name t<k>
        self.marker = marker
        self.stores: list[str] = []
        self.layout = layout
        self.regs = _Registers(pairs)
        self.lines: list[str] = []
        self.vals: dict[int, _Value] = {}
        self.label = 0
        self.now = -1
        self.branching = False  # inside the two paths of a product with 1: nothing may move
        self.restoring: list[tuple[int, list[int], list[int]]] | None = None  # product path: `restore`
        self.pinned: set[int] = set()  # registers the current node reads: never evicted or moved
        self.staging: set[int] = set()  # pairs holding a copy of a product operand
        self.temps: list[int] = []  # pairs to give back after the current node
        self.halves: list[int] = []  # unused upper halves of single-byte temporaries
        self.pending = sorted(order, key=lambda port: (ready[port], port))
        self.ready = ready
        self.alias = {}  # scale by +1: the node is its argument
        for i, n in enumerate(program.nodes):
            if n.kind not in SUPPORTED:
                raise AsmUnsupported(f"node {self.names[i]} ({n.kind}) has no AVR assembly here")
            if n.kind == "scale" and n.sign > 0:
                self.alias[i] = self.alias.get(n.args[0], n.args[0])
        self.uses: dict[int, list[int]] = {}  # node -> where it is read (as an argument or stored)
        self.stored_at: dict[int, int] = {}  # node -> when its last store happens
        for i, n in enumerate(program.nodes):
            for a in n.args:
                self.uses.setdefault(self.root(a), []).append(i)
        for port, node in program.outputs.items():
            self.uses.setdefault(self.root(node), []).append(ready[port])
            self.stored_at[self.root(node)] = max(self.stored_at.get(self.root(node), -1), ready[port])
        # keep_return: the returned value stays in registers to the end unless evicted (it is
        # stored, so it may leave them), and is returned from there instead of read back
        self.returned = next((self.root(node) for port, node in program.outputs.items()
                              if layout.outputs[port][:2] == ("out", layout.returns[0])), None)
        if keep_return and self.returned is not None:
            self.uses[self.returned].append(len(program.nodes))
        # spill slots (base, offset, bytes, free after node, free until node): the output fields
        # until their store; the state fields from their last read until their store
        last_read: dict[tuple[str, int], int] = {}
        for i, n in enumerate(program.nodes):
            for a in n.args:
                src = program.nodes[self.root(a)]
                if src.kind in ("state", "in"):
                    where = layout.inputs[src.port][:2]
                    last_read[where] = max(last_read.get(where, -1), i)
        self.slots = [(base, offset, size, last_read.get((base, offset), -1), ready[port])
                      for port, (base, offset, size) in layout.outputs.items()]
        self.spilled: dict[int, int] = {}  # node -> the slot its value waits in
        self.fused: set[int] = set()  # nodes emitted with the one before (clamp_pair)

    # ------------------------------------------------------------ helpers
    def root(self, i: int) -> int:
        return self.alias.get(i, i)

    def op(self, text: str, comment: str = "") -> None:
        self.lines.append(f"{text:<24}; {comment}" if comment else text)

    def new_label(self) -> int:
        self.label += 1
        return self.label

    def take(self, mul: bool = False, avoid_mul: bool = False) -> int:
        """A free pair; under pressure a stored value leaves the registers, and for a product
        operand a value in r16-r23 moves to another pair (after one leaves, if need be).
        avoid_mul: rather a stored value leaves than a pair of r16-r23 is taken."""
        if avoid_mul and not any(q in self.regs.free for q in OTHER_PAIRS) and self.evictable(False, spill=False):
            self.evict(False)
        p = self.regs.take(mul)
        while p is None:
            if mul:
                if not self.relocate():
                    victim = (self.evictable(True, spill=False) or self.evictable(False, spill=False)
                              or self.evictable(True) or self.evictable(False))   # spills last
                    if victim is None:
                        raise AsmUnsupported(f"node {self.names[self.now]}: no room in r16-r23 for a product's operands")
                    self.evict_node(victim[1])
            else:
                self.evict(False)
            p = self.regs.take(mul)
        return p

    def relocate(self) -> bool:
        """Move a value out of a MUL-capable pair into a free other pair (one MOVW)."""
        spare = [q for q in OTHER_PAIRS if q in self.regs.free]
        if not spare or self.branching:
            return False
        for i, v in self.vals.items():
            for p in v.pairs:
                if p in MUL_PAIRS and not {p, p + 1} & self.pinned:
                    q = self.regs.take_other()
                    self.op(f"movw r{q}, r{p}", f"t{self.names[i]} makes room for a product")
                    v.regs = [q + (r - p) if r in (p, p + 1) else r for r in v.regs]
                    v.pairs = [q if x == p else x for x in v.pairs]
                    self.regs.give([p])
                    return True
        return False

    def temp(self, nbytes: int, mul: bool = False, avoid_mul: bool = False) -> list[int]:
        """Fresh registers for nbytes, given back after the current node (a single byte may
        be the unused half of an earlier one's pair)."""
        if nbytes == 1 and not mul and self.halves:
            return [self.halves.pop()]
        out = []
        for _ in range((nbytes + 1) // 2):
            p = self.take(mul, avoid_mul)
            self.temps.append(p)
            out += [p, p + 1]
        if nbytes % 2:
            self.halves.append(out[-1])
        return out[:nbytes]

    def owned(self, nbytes: int, avoid_mul: bool = False) -> tuple[list[int], list[int]]:
        pairs = [self.take(avoid_mul=avoid_mul) for _ in range((nbytes + 1) // 2)]
        regs = [r for p in pairs for r in (p, p + 1)][:nbytes]
        return regs, pairs

    def evictable(self, mul: bool, spill: bool = True) -> tuple[int, int] | None:
        """(next read, node) of the live value to drop from the registers: a stored one needed
        last, else (if spill) one needed last that a free spill slot can hold (`spill_slot`)."""
        for need_home in (True, False) if spill and self.restoring is None else (True,):
            best = None
            for i, v in self.vals.items():
                if not v.pairs or (mul and not set(v.pairs) & set(MUL_PAIRS)):
                    continue
                if {r for p in v.pairs for r in (p, p + 1)} & self.pinned:
                    continue
                if (v.home is None) == need_home or (v.home is None and self.spill_slot(i) is None):
                    continue
                nxt = min((u for u in self.uses.get(i, []) if u > self.now), default=10**9)
                if best is None or nxt > best[0]:
                    best = (nxt, i)
            if best is not None:
                return best
        return None

    def spill_slot(self, i: int) -> int | None:
        """A field of out or s free from now until after node i's last read: an output not
        stored yet, or a state field already read for the last time (its store comes at the
        end). Node i's value can wait there."""
        nbytes = self.p.nodes[i].fmt.w // 8
        last = max(self.uses[i])
        for k, (base, offset, size, free_from, until) in enumerate(self.slots):
            if size >= nbytes and free_from < self.now and until >= last and k not in self.spilled.values():
                return k
        return None

    def evict(self, mul: bool) -> None:
        """Drop from the registers the live stored value needed last (read back from memory)."""
        if self.branching and self.restoring is None:
            raise AsmUnsupported(f"node {self.names[self.now]}: out of registers inside a branch")
        best = self.evictable(mul)
        if best is None:
            raise AsmUnsupported(f"node {self.names[self.now]}: more values live than the AVR's registers hold")
        self.evict_node(best[1])

    def evict_node(self, i: int) -> None:
        v = self.vals[i]
        if self.branching and (self.restoring is None or v.home is None):
            raise AsmUnsupported(f"node {self.names[self.now]}: out of registers inside a branch")
        if (self.restoring is not None and max(self.uses[i]) > self.now
                and all(k != i for k, _, _ in self.restoring)):
            self.restoring.append((i, list(v.regs), list(v.pairs)))
        if v.home is None:   # spilled: the value waits in a field that is free meanwhile
            k = self.spill_slot(i)
            base, offset = self.slots[k][:2]
            self.op("", f"t{self.names[i]} waits in {self.layout.names.get((base, offset), base)} until it is needed")
            self.store(base, offset, v.regs)
            self.spilled[i] = k
            v.home = (base, offset)
        else:
            self.op("", f"t{self.names[i]} leaves the registers (read back from its store)")
        self.regs.give(v.pairs)
        v.pairs, v.regs = [], []

    @staticmethod
    def pointer(base: str, offset: int, nbytes: int) -> str:
        """The pointer that reaches the field: Z for d, Y for the parts of kappa_q_t."""
        if offset + nbytes > 64:
            raise AsmUnsupported(f"field at offset {offset} is out of LDD/STD reach")
        return "Z" if base == "d" else "Y"

    def load(self, base: str, offset: int, nbytes: int, mul: bool = False, into: list[int] | None = None) -> list[int]:
        regs = into if into is not None else self.temp(nbytes, mul)
        p = self.pointer(base, offset, nbytes)
        for k, r in enumerate(regs):
            self.op(f"ldd r{r}, {p}+{offset + k}")
        return regs

    def store(self, base: str, offset: int, regs: list[int]) -> None:
        p = self.pointer(base, offset, len(regs))
        for k, r in enumerate(regs):
            self.op(f"std {p}+{offset + k}, r{r}")

    def value(self, i: int, mul: bool = False) -> list[int]:
        """The registers of node i's value (loaded, or read back, as needed), pinned until the
        node ends: no later allocation of this node evicts or moves them."""
        regs = self._value(i, mul)
        self.pinned |= set(regs) - {ZERO}
        return regs

    def _value(self, i: int, mul: bool) -> list[int]:
        i = self.root(i)
        n = self.p.nodes[i]
        if n.kind in ("state", "in"):
            base, offset, nbytes = self.layout.inputs[n.port]
            if nbytes != n.fmt.w // 8:
                raise AsmUnsupported(f"node {self.names[i]}: field width differs from its format")
            return self.load(base, offset, nbytes, mul and nbytes == 2)   # halves are staged
        if n.kind == "const":
            raise AsmUnsupported(f"node {self.names[i]}: a constant used as a value")
        v = self.vals[i]
        if not v.regs:
            if self.branching and self.restoring is None:
                raise AsmUnsupported(f"node {self.names[self.now]}: a value read back inside a branch")
            v.regs, v.pairs = self.owned(n.fmt.w // 8)
            self.load(v.home[0], v.home[1], n.fmt.w // 8, into=v.regs)
        return v.regs

    def sign_of(self, reg: int) -> int:
        """A register holding 0x00 or 0xFF, the sign of reg's bit 7."""
        if reg == ZERO:
            return ZERO
        s = self.temp(1)[0]
        self.fill_sign([s], reg)
        return s

    def extended(self, regs: list[int], nbytes: int) -> list[int]:
        if len(regs) >= nbytes:
            return regs[:nbytes]
        s = self.sign_of(regs[-1])
        return regs + [s] * (nbytes - len(regs))

    def copy(self, dst: list[int], src: list[int]) -> None:
        k = 0
        while k < len(dst):
            if (k + 1 < len(dst) and dst[k] % 2 == 0 and dst[k + 1] == dst[k] + 1 and src[k] % 2 == 0
                    and src[k + 1] == src[k] + 1 and src[k] != ZERO):
                if dst[k] != src[k]:
                    self.op(f"movw r{dst[k]}, r{src[k]}")
                k += 2
                continue
            if src[k] == ZERO:
                self.op(f"clr r{dst[k]}")
            elif dst[k] != src[k]:
                self.op(f"mov r{dst[k]}, r{src[k]}")
            k += 1

    def set_const(self, dst: list[int], q: int) -> None:
        for r, b in zip(dst, _bytes(q, len(dst))):
            if b == 0:
                self.op(f"clr r{r}")
            elif r >= 16:
                self.op(f"ldi r{r}, {b}")
            else:
                self.op(f"ldi r{SCRATCH}, {b}")
                self.op(f"mov r{r}, r{SCRATCH}")

    def shift_bits(self, regs: list[int], bits: int, left: bool) -> None:
        for _ in range(bits):
            if left:
                self.op(f"lsl r{regs[0]}")
                for r in regs[1:]:
                    self.op(f"rol r{r}")
            else:
                self.op(f"asr r{regs[-1]}")
                for r in reversed(regs[:-1]):
                    self.op(f"ror r{r}")

    def fresh(self, regs: list[int]) -> bool:
        """regs are distinct registers of this node's temporaries (may be changed in place)."""
        return (len(set(regs)) == len(regs) and ZERO not in regs
                and all(r - r % 2 in self.temps for r in regs))

    def writable(self, regs: list[int]) -> list[int]:
        """regs, or a copy of them, that the caller may change in place."""
        if self.fresh(regs):
            return regs
        out = self.temp(len(regs))
        self.copy(out, regs)
        return out

    def shifted(self, regs: list[int], s: int, nbytes: int, spare: int = 0, dst: list[int] | None = None,
                in_place: bool = False) -> list[int]:
        """regs (a signed value) times 2^s (s < 0: floor of the division), as nbytes.

        Whole bytes are renaming; the remaining bits are shifted in a fresh copy. spare: proven
        spare high bits of the result (left) or of the value (right), which lets a shift by
        8 k + b with b >= 5 be 8 (k + 1) bytes and 8 - b bits the other way (exact).
        A right shift reads the bytes of regs above nbytes; a left shift does not need them.
        dst: where a right shift by the trick may leave its result instead of a fresh copy (the
        byte that falls off goes through the scratch register); the caller copies what comes
        back if it is not dst. in_place: regs may be changed there (they die on this path)."""
        if s == 0:
            return self.extended(regs, nbytes)
        k, b = divmod(abs(s), 8)
        trick = b >= 5 and spare >= 8 - b
        if s > 0:
            x = self.extended(regs, nbytes)
            if k >= nbytes:
                return [ZERO] * nbytes
            if b == 0:
                return [ZERO] * k + x[:nbytes - k]
            if trick:   # (x << 8 (k + 1)) >> (8 - b): the byte below starts at zero
                if self.fresh(x[:nbytes - k - 1]):   # x's own registers, under a cleared one
                    w = self.temp(1) + x[:nbytes - k - 1]
                else:
                    w = self.temp(nbytes - k)
                    self.copy(w[1:], x[:nbytes - k - 1])
                self.op(f"clr r{w[0]}")
                self.shift_bits(w, 8 - b, left=False)
            else:
                w = self.writable(x[:nbytes - k])
                self.shift_bits(w, b, left=True)
            return [ZERO] * k + w
        x = self.extended(regs, max(len(regs), nbytes))
        if k >= len(x):
            return self.extended([self.sign_of(x[-1])], nbytes)
        if b == 0:
            return self.extended(x[k:], nbytes)
        # the result's bytes come from x[k : k + nbytes + 1]: one byte above gives the bits in;
        # with that byte the trick needs no spare bits, and a sign byte made for it (3 cycles)
        # pays where it saves more bit steps than that
        above = len(x) > k + nbytes
        if b >= 5 and not trick and (above or (8 - b) * (nbytes + 1) + 3 < b * nbytes):
            if dst is not None:   # the sign byte above is made in dst, then shifted with it
                return self.shift_into(dst, x[k:k + nbytes + 1], 8 - b, sign_first=True, in_place=in_place)
            x, trick = self.extended(x, k + nbytes + 1), True
        if trick:   # (x << (8 - b)) >> 8 (k + 1): x has 8 - b spare bits, or a byte above
            if dst is not None:
                return self.shift_into(dst, x[k:k + nbytes + 1], 8 - b, sign_first=False, in_place=in_place)
            w = self.writable(x[k:k + nbytes + 1])
            self.shift_bits(w, 8 - b, left=True)
            return self.extended(w[1:], nbytes)
        w = self.writable(x[k:k + nbytes + 1])
        self.shift_bits(w, b, left=False)
        return self.extended(w, nbytes)

    def shift_into(self, dst: list[int], window: list[int], bits: int, sign_first: bool,
                   in_place: bool = False) -> list[int]:
        """dst = bytes 1.. of window << bits (the right-shift trick of `shifted`), the byte
        that falls off in the scratch register. Missing bytes of window above are its sign:
        made before the shift if sign_first (the bits come in from there), else after.
        in_place: window's registers may be changed: shifted where they are and then copied
        to dst but for the byte that falls off (one MOV less)."""
        target = [SCRATCH] + dst
        n = min(len(window), len(target))
        if in_place and sign_first and ZERO not in window[:n] and len(set(window[:n])) == n:
            work = window[:n] + target[n:]
            if n < len(target):
                self.fill_sign(target[n:], window[n - 1])
            self.shift_bits(work, bits, left=True)
            self.copy(dst[:n - 1], work[1:n])
            return dst
        self.copy(target[:n], window[:n])
        if sign_first and n < len(target):
            self.fill_sign(target[n:], target[n - 1])
            n = len(target)
        self.shift_bits(target[:n], bits, left=True)
        if n < len(target):
            self.fill_sign(target[n:], target[n - 1])
        return dst

    def fill_sign(self, regs: list[int], of: int) -> None:
        """regs = 0x00 or 0xFF each, the sign of register of."""
        self.op(f"mov r{regs[0]}, r{of}")
        self.op(f"lsl r{regs[0]}")
        self.op(f"sbc r{regs[0]}, r{regs[0]}", "0xFF if negative")
        for r in regs[1:]:
            self.op(f"mov r{r}, r{regs[0]}")

    def operand(self, i: int, s: int, nbytes: int, mul: bool = False) -> list[int] | int:
        """Node i aligned by s in nbytes: registers, or the integer if node i is a constant."""
        n = self.p.nodes[self.root(i)]
        if n.kind == "const":
            return n.q << s if s >= 0 else n.q >> -s
        spare = headroom(n, n.fmt.f, n.fmt.w)
        if nbytes * 8 > n.fmt.w:
            spare += nbytes * 8 - n.fmt.w
        return self.shifted(self.consumed(i, mul), s, nbytes, max(spare - s, 0) if s > 0 else spare)

    def read_last_here(self, root: int) -> bool:
        """Whether the current node is the last to read node root's value, and reads it once
        (no later node, nor a later store, needs its registers)."""
        args = [self.root(a) for a in self.p.nodes[self.now].args]
        return (args.count(root) == 1 and max(self.uses[root]) == self.now
                and self.stored_at.get(root, -1) < self.now)

    def consumed(self, i: int, mul: bool = False) -> list[int]:
        """Node i's registers; at its last read they become this node's temporaries."""
        root = self.root(i)
        v = self.vals.get(root)
        if v is None or not self.read_last_here(root) or self.branching:
            return self.value(i, mul)
        regs = self.value(i, mul)
        self.temps += v.pairs
        del self.vals[root]
        return regs

    # ------------------------------------------------------------ results
    def result(self, i: int, n: FNode, work: list[int], pairs: list[int]) -> None:
        """Node i from its working value (owned registers): post shift, rounding, narrowing."""
        regs = work
        self.temps += pairs   # shifted in place; `define` keeps the pairs the result lies in
        pairs = []
        if n.post < 0 and n.rounding == "nearest":   # only the bytes the shift below reads
            self.add_half(regs[: (-n.post) // 8 + n.fmt.w // 8 + 1], -n.post)
        if n.post != 0:
            spare = headroom(n, n.work_f, n.work)
            if n.post < 0 and n.rounding == "nearest":
                spare = max(spare - 1, 0)
            regs = self.shifted(regs, n.post, n.fmt.w // 8, max(spare - n.post, 0) if n.post > 0 else spare)
        self.define(i, regs[: n.fmt.w // 8], pairs)

    def define(self, i: int, regs: list[int], pairs: list[int]) -> None:
        """Node i's value is regs; it keeps the pairs regs lie in (from `pairs` or temps).

        A 16-bit value split over two pairs (after a byte shift) is first moved into one."""
        need = {r - r % 2 for r in regs if r != ZERO}
        if len(regs) == 2 and len(need) == 2 and ZERO not in regs:
            q = self.temp(2)
            self.copy(q, regs)
            regs, need = q, {q[0]}
        self.halves = [h for h in self.halves if h - h % 2 not in need]
        keep = [p for p in need if p in pairs or p in self.temps]
        for p in keep:
            if p in self.temps:
                self.temps.remove(p)
        for p in pairs:
            if p not in keep:
                self.regs.give([p])
        self.vals[i] = _Value(list(regs), keep)

    def add_const(self, regs: list[int], q: int, subtract: bool = False) -> None:
        """regs += q (or -= q); q's low zero bytes change nothing and carry nothing: skipped."""
        qbytes = _bytes(q, len(regs))
        first = next((k for k, b in enumerate(qbytes) if b), len(regs))
        for k in range(first, len(regs)):
            r, b, src = regs[k], qbytes[k], ZERO
            if b or k == first:
                self.op(f"ldi r{SCRATCH}, {b}")
                src = SCRATCH
            self.op(f"{('sub' if k == first else 'sbc') if subtract else ('add' if k == first else 'adc')} r{r}, r{src}")

    def add_half(self, regs: list[int], s: int) -> None:
        """regs += 2^(s - 1): rounding to nearest before a right shift by s drops the low s
        bits. Where s is whole bytes, the byte below the kept ones only lends its bit 7 as the
        carry (LSL; it is dropped), so no immediate is loaded."""
        j = s // 8 - 1
        if s % 8:
            self.add_const(regs, 1 << (s - 1))
            return
        if regs[j] == ZERO:   # 0 + 0x80 carries nothing
            return
        self.op(f"lsl r{regs[j]}", "its bit 7 rounds (the byte is dropped)")
        for r in regs[j + 1:]:
            self.op(f"adc r{r}, r{ZERO}")

    def work_copy(self, x: list[int] | int, nbytes: int, keep: list[int] | int = ()) -> tuple[list[int], list[int]]:
        """Registers the node owns holding x: x's own if they are temporaries, else a copy.
        keep: registers the node still reads (the other operand), never taken for x."""
        if not isinstance(x, int) and len(x) == nbytes and self.fresh(x):
            pairs = sorted({r - r % 2 for r in x})
            for p in pairs:
                self.temps.remove(p)
            return list(x), pairs
        spare = self.spare_halves(x, nbytes, [] if isinstance(keep, int) else keep)
        if spare is not None:   # zero bytes (of a byte shift) go to unused halves of x's pairs
            regs = list(x)
            for k in [k for k, r in enumerate(regs) if r == ZERO]:
                regs[k] = spare.pop()
                self.op(f"clr r{regs[k]}")
                self.halves = [h for h in self.halves if h != regs[k]]
            pairs = sorted({r - r % 2 for r in regs})
            for p in pairs:
                self.temps.remove(p)
            return regs, pairs
        regs, pairs = self.owned(nbytes)
        if isinstance(x, int):
            self.set_const(regs, x)
        else:
            self.copy(regs, x)
        return regs, pairs

    def spare_halves(self, x: list[int] | int, nbytes: int, keep: list[int]) -> list[int] | None:
        """For x of this node's temporaries but for some zero bytes: the registers of x's pairs
        that x does not use, if there are enough for its zero bytes (else None)."""
        if isinstance(x, int) or len(x) != nbytes or ZERO not in x:
            return None
        used = [r for r in x if r != ZERO]
        if len(set(used)) != len(used) or not all(r - r % 2 in self.temps for r in used):
            return None
        spare = sorted({p + h for p in {r - r % 2 for r in used} for h in (0, 1)} - set(used) - set(keep))
        return spare if len(spare) >= nbytes - len(used) else None

    def compare(self, regs: list[int], y: list[int] | int, zero_flag: bool = False) -> None:
        """cp / cpc of regs with y (registers or an integer): then brlt / brge are signed. The
        low bytes where an integer y is 0 are not compared (x - 0 never borrows, so the carry,
        sign and overflow are those of the rest), unless zero_flag: Z (breq / brne) is wanted."""
        first = 0
        if isinstance(y, int) and not zero_flag:
            while first < len(regs) - 1 and _bytes(y, len(regs))[first] == 0:
                first += 1
        for k, r in enumerate(regs):
            if k < first:
                continue
            ins = "cp" if k == first else "cpc"
            if isinstance(y, int):
                b = _bytes(y, len(regs))[k]
                if b == 0:
                    self.op(f"{ins} r{r}, r{ZERO}")
                elif k == first and r >= 16:
                    self.op(f"cpi r{r}, {b}")
                else:
                    self.op(f"ldi r{SCRATCH}, {b}")
                    self.op(f"{ins} r{r}, r{SCRATCH}")
            else:
                self.op(f"{ins} r{r}, r{y[k]}")

    def byte_compare(self, top: int, v: int, branch: str, label: int, comment: str) -> None:
        """Compare the signed byte in top with v (-128..127) and `branch` (brlt / brge) to label."""
        if top >= 16:
            self.op(f"cpi r{top}, {v & 0xFF}")
        else:
            self.op(f"ldi r{SCRATCH}, {v & 0xFF}")
            self.op(f"cp r{top}, r{SCRATCH}")
        self.op(f"{branch} {label}f", comment)

    def top_byte_test(self, top: int, c: int, nbytes: int, branch: str, label: int) -> None:
        """Branch to label on the top byte alone: "above" if top > the top byte of c (then the
        value is above c), "below" if top < it (the value is below c)."""
        c_top = c >> (8 * (nbytes - 1))   # signed
        if branch == "below":
            self.byte_compare(top, c_top, "brlt", label, f"below {c} by the top byte")
        elif c_top < 127:
            self.byte_compare(top, c_top + 1, "brge", label, f"above {c} by the top byte")

    def clamp(self, regs: list[int], lo: int, hi: int) -> None:
        """regs = min(max(regs, lo), hi) in place (lo <= hi). Inside, where the top byte lies
        strictly between those of lo and hi, two byte compares decide it (the usual case); a
        top byte at or above hi's is above lo, and one at or below lo's below hi, so then one
        full compare does."""
        n = len(regs)
        other, done = self.new_label(), self.new_label()   # other: the lo side (split), else past it
        split = (hi >> (8 * (n - 1))) - (lo >> (8 * (n - 1))) >= 2
        if split:
            self.byte_compare(regs[-1], (lo >> (8 * (n - 1))) + 1, "brlt", other, "the top byte is not above lo's")
            self.top_byte_test(regs[-1], hi, n, "below", done)
        else:
            self.compare(regs, lo)
            self.op(f"brge {other}f", f">= {lo}")
            self.set_const(regs, lo)
            self.op(f"rjmp {done}f")
            self.op(f"{other}:")
        self.compare(regs, hi + 1)   # here the value is at least lo
        self.op(f"brlt {done}f", f"<= {hi}")
        self.set_const(regs, hi)
        if split:   # the top byte at or below lo's: below hi
            self.op(f"rjmp {done}f")
            self.op(f"{other}:")
            self.compare(regs, lo)
            self.op(f"brge {done}f", f">= {lo}")
            self.set_const(regs, lo)
        self.op(f"{done}:")

    # ------------------------------------------------------------ nodes
    def _state(self, i, n):
        pass  # read where used

    _in = _state
    _const = _state

    def two_operands(self, n: FNode):
        """(registers the node owns holding its aligned first operand, their pairs, the aligned
        second operand: registers or an integer) in the node's working width."""
        w = n.work // 8
        x = self.operand(n.args[0], n.align[0], w)
        y = self.operand(n.args[1], n.align[1], w)
        if n.kind == "add" and self.cheaper_in(y, x, w):   # x + y = y + x: work in y's registers
            x, y = y, x
        return (*self.work_copy(x, w, y), y)

    def cheaper_in(self, y: list[int] | int, x: list[int] | int, w: int) -> bool:
        """Whether a work copy of y costs less than one of x (`work_copy`): y's registers are
        this node's to change (its last use), or but for zero bytes its pairs' unused halves
        can take, while x's are not."""
        def own(v, other):
            return not isinstance(v, int) and len(v) == w and (
                self.fresh(v) or self.spare_halves(v, w, [] if isinstance(other, int) else other) is not None)
        return own(y, x) and not own(x, y)

    def _additive(self, i, n):
        regs, pairs, y = self.two_operands(n)
        w = n.work // 8
        if isinstance(y, int):
            self.add_const(regs, y, subtract=n.kind == "sub")
        else:
            carry = False   # adding the zero low bytes of a left-shifted y changes nothing
            for k in range(w):
                if y[k] == ZERO and not carry:
                    continue
                ins = ("add", "adc", "sub", "sbc")[carry + 2 * (n.kind == "sub")]
                self.op(f"{ins} r{regs[k]}, r{y[k]}")
                carry = True
        self.result(i, n, regs, pairs)

    _add = _additive
    _sub = _additive

    def bound_by_sign(self, n: FNode) -> int | None:
        """The argument of fmax / fmin n that the sign of the other decides against: a bound
        never positive for fmax (x >= 0 is the maximum), never negative for fmin (x < 0 is the
        minimum); the torque clamp's u_lo <= 0 <= u_hi (eq. 21). None if neither is."""
        return self.sign_bound(n, -1 if n.kind == "fmax" else 1, constants=False)

    def _extremum(self, i, n):
        if self.clamp_pair(i, n):
            return
        w = n.work // 8
        keep = self.new_label()
        j = self.bound_by_sign(n)
        if j is None:
            regs, pairs, y = self.two_operands(n)
            if isinstance(y, int):   # most values are far from the bound: the top byte decides
                self.top_byte_test(regs[-1], y, w, "below" if n.kind == "fmin" else "above", keep)
        else:
            regs, pairs = self.work_copy(self.operand(n.args[1 - j], n.align[1 - j], w), w)
            y = self.bound_after_sign_test(n, j, regs[-1], keep)
        self.bound_unless(n.kind, regs, y, keep)
        self.branching = False
        self.op(f"{keep}:")
        self.result(i, n, regs, pairs)

    def bound_unless(self, kind: str, regs: list[int], y: list[int] | int, keep: int) -> None:
        """fmin / fmax against the bound y: branch to keep where regs is on its side of y
        (below for fmin, at or above for fmax), else regs = y."""
        self.compare(regs, y)
        self.op(f"{'brlt' if kind == 'fmin' else 'brge'} {keep}f")
        if isinstance(y, int):
            self.set_const(regs, y)
        else:
            self.copy(regs, y)

    def room_for_bound(self) -> None:
        """Two free pairs before a sign test, for the bound its branch loads (nothing may be
        evicted inside the branch)."""
        while len(self.regs.free) < 2 and self.evictable(False):
            self.evict(False)

    def bound_after_sign_test(self, n: FNode, j: int, top: int, keep: int) -> list[int]:
        """For fmax / fmin n with the bound argument j (`bound_by_sign`): branch to keep where
        the sign of the other (its top byte in top) decides, then load the bound, which only
        the other half of the values compares with. Leaves `branching` on (nothing may move
        until keep); returns the bound's registers."""
        self.room_for_bound()
        self.op(f"tst r{top}")
        self.op(f"{'brpl' if n.kind == 'fmax' else 'brmi'} {keep}f",
                "x >= 0 >= the bound" if n.kind == "fmax" else "x < 0 <= the bound")
        self.branching = True
        return self.bound_operand(n, j)

    _fmin = _extremum
    _fmax = _extremum

    def sign_bound(self, n: FNode, want: int, constants: bool = True) -> int | None:
        """The argument of fmax (want -1) / fmin (want +1) n that is a bound of that proven
        sign (a constant, unless not constants, or a derived constant in `Layout.signs`)
        against a non-constant."""
        for j in (1, 0):
            a, b = (self.p.nodes[self.root(k)] for k in (n.args[j], n.args[1 - j]))
            if b.kind == "const":
                continue
            if (constants and a.kind == "const"
                    and (a.q << n.align[j] if n.align[j] >= 0 else a.q >> -n.align[j]) * want >= 0):
                return j
            if a.kind == "in" and self.layout.signs.get(a.port) == want:
                return j
        return None

    def clamp_pair(self, i: int, n: FNode) -> bool:
        """fmax(x, lo) read only by the next node that computes, fmin(., hi), with
        lo <= 0 <= hi: x's sign picks the one bound that can bind, and only that one is loaded
        and compared (one sign test for the two). Emits both nodes (the fmin's result); False
        where it does not apply."""
        k = next((k for k in range(i + 1, len(self.p.nodes)) if self.p.nodes[k].kind not in ("state", "in", "const")),
                 None)   # the next node that emits code
        if n.kind != "fmax" or n.post != 0 or k is None or self.uses.get(i) != [k]:
            return False
        m = self.p.nodes[k]
        lo_j, hi_j = self.sign_bound(n, -1), self.sign_bound(m, 1) if m.kind == "fmin" else None
        if (lo_j is None or hi_j is None or self.root(m.args[1 - hi_j]) != i or m.align[1 - hi_j] != 0
                or m.work != n.work or self.branching):
            return False
        w = n.work // 8
        regs, pairs = self.work_copy(self.operand(n.args[1 - lo_j], n.align[1 - lo_j], w), w)
        self.room_for_bound()
        negative, done = self.new_label(), self.new_label()
        self.op(f"tst r{regs[-1]}")
        self.op(f"brmi {negative}f", f"x < 0: only lo can bind (t{self.names[k]} = fmin of it)")
        self.branching = True
        for node, j, label in ((m, hi_j, negative), (n, lo_j, done)):
            temps, halves = list(self.temps), list(self.halves)
            y = self.bound_operand(node, j)
            if isinstance(y, int):   # the top byte decides values far from the bound
                top = y >> (8 * (w - 1))
                if (node is m and top > 0) or (node is n and top < -1):
                    self.top_byte_test(regs[-1], y, w, "below" if node is m else "above", done)
            self.bound_unless(node.kind, regs, y, done)
            if node is m:
                self.op(f"rjmp {done}f")
            self.op(f"{label}:")
            self.regs.give([p for p in self.temps if p not in temps])   # the other path's room
            self.temps, self.halves = temps, halves
        self.branching = False
        self.result(k, m, regs, pairs)
        self.fused.add(k)
        return True

    def bound_operand(self, n: FNode, j: int) -> list[int] | int:
        """Bound argument j of fmin / fmax n in the working width (a never negative bound of
        fmin: zero bytes above, no sign byte)."""
        w = n.work // 8
        b = self.p.nodes[self.root(n.args[j])]
        if b.kind != "const" and n.kind == "fmin" and n.align[j] == 0 and b.fmt.w // 8 < w:
            return self.value(n.args[j]) + [ZERO] * (w - b.fmt.w // 8)
        return self.operand(n.args[j], n.align[j], w)

    def free_mul(self) -> int:
        return sum(p in self.regs.free for p in MUL_PAIRS)

    def staged(self, regs) -> list[int]:
        """regs (two bytes, a _Memory half or an integer) in r16-r23, where MULS and MULSU
        read them."""
        if isinstance(regs, (_Memory, int)):
            if isinstance(regs, int):
                out = self.temp(2, mul=True)
                self.set_const(out, regs)
            else:
                out = self.load(regs.base, regs.offset, 2, mul=True)
            self.pinned |= set(out)
            self.staging.add(out[0])
            return out
        if all(16 <= r <= 23 for r in regs):
            self.pinned |= set(regs)
            return regs
        out = self.temp(2, mul=True)
        self.copy(out, regs)
        self.pinned |= set(out)
        self.staging.add(out[0])
        return out

    def staged_byte(self, reg: int) -> list[int]:
        """One byte in r16-r23 (the factor a product multiplies alone), copied only if not there."""
        if 16 <= reg <= 23:
            self.pinned.add(reg)
            return [reg]
        out = self.temp(1, mul=True)
        self.op(f"mov r{out[0]}, r{reg}")
        self.pinned |= set(out)
        self.staging.add(out[0] - out[0] % 2)
        return out

    def release(self, regs: list[int]) -> None:
        """Give back this node's temporaries among regs early: the next step may use them."""
        for p in sorted({r - r % 2 for r in regs if r != ZERO}):
            if p in self.temps:
                self.temps.remove(p)
                self.halves = [h for h in self.halves if h - h % 2 != p]
                self.regs.give([p])
        self.pinned -= set(regs)

    def unstage(self, regs: list[int]) -> None:
        """Give back a staging copy (`staged`) once its product is done."""
        p = regs[0] - regs[0] % 2
        if p in self.staging:
            self.staging.discard(p)
            self.release(regs)

    def product(self, a: list[int], b: list[int], out: list[int], unsigned_a: bool = False,
                sign_byte: bool = False) -> None:
        """out (4 fresh registers) = a b, 16 x 16 -> 32 exact; a unsigned if unsigned_a; with
        sign_byte, a's high byte is only the sign of its low byte, which alone is multiplied."""
        sequence = MUS_SEQUENCE if unsigned_a else M8X16_SEQUENCE if sign_byte else M16_SEQUENCE
        names = {"a0": a[0], "a1": a[1], "b0": b[0], "b1": b[1], "z": ZERO_OF_PRODUCT,
                 **{f"o{k}": r for k, r in enumerate(out)}}
        for line in render_sequence(sequence, {k: f"r{v}" for k, v in names.items()}):
            self.op(line)

    def add_high_half(self, acc: list[int], a: list[int], b: list[int]) -> None:
        """acc += floor(a b / 2^16) for unsigned a, signed b (16 bits each).

        The product sequence for unsigned a without its low byte, which only the carry needs:
        byte 1 goes to r27 and bytes 2-3 to one pair; then the sign of byte 3 in r27."""
        h = self.temp(2)
        sequence = ["mov o1, r1" if line == "movw o0, r0" else line for line in MUS_SEQUENCE]
        names = {"a0": a[0], "a1": a[1], "b0": b[0], "b1": b[1], "z": ZERO_OF_PRODUCT,
                 "o1": SCRATCH, "o2": h[0], "o3": h[1]}
        for line in render_sequence(sequence, {k: f"r{v}" for k, v in names.items()}):
            self.op(line)
        t1 = SCRATCH
        self.op(f"mov r{t1}, r{h[1]}")
        self.op(f"lsl r{t1}")
        self.op(f"sbc r{t1}, r{t1}", "0xFF if negative")
        self.op(f"add r{acc[0]}, r{h[0]}")
        self.op(f"adc r{acc[1]}, r{h[1]}")
        self.op(f"adc r{acc[2]}, r{t1}")
        self.op(f"adc r{acc[3]}, r{t1}")
        self.release(h)

    def multiply(self, n: FNode, out: list[int] | None = None) -> tuple[list[int], list[int]]:
        """The working value of product node n, in out or (None) in registers taken once the
        first operands sit in r16-r23; returns (registers, pairs taken)."""
        ops = []
        for j, arg in enumerate(n.args):
            w = 2 if operand_bits(self.p, n, j) == 16 else 4
            src = self.p.nodes[self.root(arg)]
            if src.kind in ("state", "in") and w == 4 and n.align[j] == 0:
                ops.append(_Memory(*self.layout.inputs[src.port][:2]))   # halves loaded when staged
                continue
            x = self.operand(arg, n.align[j] if src.kind == "const" else 0, src.fmt.w // 8, mul=True)
            if isinstance(x, int):   # a literal: loaded when staged
                if w != 2:
                    raise AsmUnsupported(f"node {self.names[self.now]}: a 32-bit literal factor")
                ops.append(x)
                continue
            x = x[:w] if n.narrow[j] else x
            if n.align[j] > 0:
                x = self.shifted(x, n.align[j], w)
            ops.append(x)
        a, b = ops
        if isinstance(a, int) and n.prim == "m16":   # the product commutes: the literal second
            a, b = b, a
        if isinstance(a, int):
            raise AsmUnsupported(f"node {self.names[self.now]}: a literal as the 32-bit factor")
        return self.product_of(n.prim, a, b, out, fits24=bool(n.fits24 and n.fits24[0]))

    def product_of(self, prim: str, a, b, out: list[int] | None = None,
                   fits24: bool = False) -> tuple[list[int], list[int]]:
        """The working value of `prim` (codegen.fixed.program) of a and b (registers, a
        _Memory or, for b, an integer), in out or in registers taken here: (registers, pairs).
        fits24: a's integer fits 24 bits (m32x16), so hi(a) b is its third byte times b."""
        pairs: list[int] = []
        if out is None:   # r16-r23 must keep two pairs for the operands (a third is spare)
            out, pairs = self.owned(4, avoid_mul=self.free_mul() < 4)
        if isinstance(b, int):   # a literal factor: loaded where the product reads it
            b = self.staged(b)
        if prim == "m16":
            sa, sb = self.staged(a), self.staged(b)
            self.product(sa, sb, out)
            self.unstage(sa)
            self.unstage(sb)
        elif prim == "m32x16":   # (the 24-bit factor's third byte alone is multiplied)
            bs = self.staged(b)
            byte = fits24 and isinstance(a, list) and a[2] != ZERO
            ah = self.staged_byte(a[2]) + a[3:] if byte else self.staged(a[2:])
            self.product(ah, bs, out, sign_byte=fits24)
            self.unstage(ah)
            al = self.staged(a[:2])
            self.add_high_half(out, al, bs)
            self.unstage(al)
            self.unstage(bs)
        elif prim == "m32x32":   # at most two operands in r16-r23 at a time
            ah, bh = self.staged(a[2:]), self.staged(b[2:])
            self.product(ah, bh, out)
            self.unstage(bh)
            bl = self.staged(b[:2])
            self.add_high_half(out, bl, ah)
            self.unstage(bl)
            self.unstage(ah)
            al, bh = self.staged(a[:2]), self.staged(b[2:])
            self.add_high_half(out, al, bh)
            self.unstage(al)
            self.unstage(bh)
        else:
            raise AsmUnsupported(f"product {prim}")
        return out, pairs

    def _mul(self, i, n):
        if n.unit is None:
            self.result(i, n, *self.multiply(n))
            return
        j, one = n.unit
        w = n.fmt.w // 8
        for a in n.args:   # in registers before the branch: no value moves inside it
            if self.p.nodes[self.root(a)].kind not in ("state", "in", "const"):
                self.value(a)
        # nothing moves on the bypass, so its room is made first (ROOM_BEFORE_UNIT); the
        # product path may take the registers of stored values and reads them back at its end
        while len(self.regs.free) < ROOM_BEFORE_UNIT and self.evictable(False):
            self.evict(False)
        final, final_pairs = self.owned(w)
        self.branching = True
        product, done = self.new_label(), self.new_label()
        self.branch_unless_one(n.args[j], one, product)
        other = self.root(n.args[1 - j])
        o = self.p.nodes[other]
        shift = n.fmt.f - o.fmt.f
        x = self.value(other)
        nb = max(w, o.fmt.w // 8)
        if shift < 0 and n.rounding == "nearest":
            x = self.writable(self.extended(x, nb))
            self.add_half(x, -shift)
        bypass = self.shifted(x, shift, nb, dst=final, in_place=self.read_last_here(other))
        if bypass is not final:
            self.copy(final, bypass[:w])
        self.op(f"rjmp {done}f")
        self.op(f"{product}:")
        self.end_node()   # the paths exclude each other: the product reuses the registers
        self.restoring = []
        if n.post == 0 and w == 4:
            self.multiply(n, final)
        else:
            self.result(-1, n, *self.multiply(n))
            v = self.vals.pop(-1)
            self.copy(final, v.regs)
            self.regs.give(v.pairs)
        self.end_node()
        self.restore()
        self.op(f"{done}:")
        self.branching = False
        self.vals[i] = _Value(final, final_pairs)

    def restore(self) -> None:
        """End of the product path of a unit factor: the stored values it took the registers of
        are read back into them, so that both paths join with the same registers."""
        taken, self.restoring = self.restoring, None
        for i, _, _ in taken:
            v = self.vals[i]
            self.regs.give(v.pairs)
        for i, regs, pairs in taken:
            v = self.vals[i]
            for p in pairs:
                self.regs.free.remove(p)
            self.op("", f"t{self.names[i]} back in its registers")
            self.load(v.home[0], v.home[1], len(regs), into=regs)
            v.regs, v.pairs = regs, pairs

    def branch_unless_one(self, i: int, one: int, product: int) -> None:
        """Branch to product unless node i's integer is `one`. A derived constant (in d) is
        tested byte by byte from memory through the scratch register: no pair is held across
        the two paths, and the first byte that differs decides. Only the bytes from the one
        holding one's bit up are read: the setter caps a unit port at one (program.unit_q), and
        an integer no greater than one with those bytes equal to one's is one."""
        node = self.p.nodes[self.root(i)]
        base, offset, nbytes = self.layout.inputs[node.port] if node.kind == "in" else ("", 0, 0)
        if base != "d":
            self.compare(self.value(i), one, zero_flag=True)
            self.op(f"brne {product}f", NOT_ONE)
            return
        assert one & (one - 1) == 0, "one is a power of two (program.unit_q)"
        for k in reversed(range((one.bit_length() - 1) // 8, nbytes)):   # the top byte first
            self.op(f"ldd r{SCRATCH}, Z+{offset + k}")
            self.op(f"cpi r{SCRATCH}, {_bytes(one, nbytes)[k]}")
            self.op(f"brne {product}f", NOT_ONE)

    def _periodic(self, i, n):
        """sin / cos by the table in flash (codegen.fixed.program.TableSpec, kind periodic):
        phase = floor(x mult / 2^-shift) + offset (mod 2^16), then T[idx] + floor((T[idx + 1]
        - T[idx]) frac / 256) with idx, frac the phase's high and low bytes."""
        t = n.table
        src = self.p.nodes[self.root(n.args[0])]
        x = self.operand(n.args[0], 0, src.fmt.w // 8, mul=True)
        x = x[:2] if t.prim == "m16" else self.extended(x, 4)
        product, pairs = self.product_of(t.prim, x, t.mult)
        self.temps += pairs
        phase = self.writable(self.shifted(product, t.shift, 2))
        self.release([r for r in product if r - r % 2 != phase[0] - phase[0] % 2
                      and r - r % 2 != phase[1] - phase[1] % 2])
        if t.offset:
            self.add_const(phase, t.offset)
        self.interpolate(i, "kappa_table_sin", phase)   # the C's name of the sin table

    def _tanh(self, i, n):
        """tanh by the table in flash (TableSpec, kind saturating): phase = clamp(sh(x, shift),
        -2^15, 2^15 - 1) + 2^15, x first clamped so that a left shift cannot overflow."""
        t = n.table
        src = self.p.nodes[self.root(n.args[0])]
        x = self.writable(self.extended(self.operand(n.args[0], 0, src.fmt.w // 8), 4))
        if t.shift >= 0:
            limit = 1 << max(15 - t.shift, 0)
            self.clamp(x, -limit, limit)
        p = self.writable(self.shifted(x, t.shift, 4))
        self.clamp(p, -(1 << 15), (1 << 15) - 1)
        phase = p[:2]
        self.add_const(phase, t.offset)
        self.interpolate(i, "kappa_table_tanh", phase)   # the C's name of the tanh table

    def interpolate(self, i: int, table: str, phase: list[int]) -> None:
        """Node i = T[idx] + floor((T[idx + 1] - T[idx]) frac / 256), (frac, idx) = phase."""
        frac, idx = phase
        y0 = self.temp(2, avoid_mul=True)
        y1 = self.temp(2, mul=True)   # becomes T[idx + 1] - T[idx], whose high byte MULSU reads
        keep = self.temp(2)
        self.op(f"movw r{keep[0]}, r30", "keep d while Z reads the table")
        self.op(f"ldi r30, lo8({table})")
        self.op(f"ldi r31, hi8({table})")
        for _ in range(2):   # + 2 idx: int16 entries
            self.op(f"add r30, r{idx}")
            self.op(f"adc r31, r{ZERO}")
        for k, r in enumerate(y0 + y1):
            self.op(f"lpm r{r}, Z+" if k < 3 else f"lpm r{r}, Z")
        self.op(f"movw r30, r{keep[0]}")
        self.release(keep)
        self.op(f"sub r{y1[0]}, r{y0[0]}")
        self.op(f"sbc r{y1[1]}, r{y0[1]}", "T[idx + 1] - T[idx]")
        d_hi, f = y1[1], frac
        if not 16 <= frac <= 23:   # MULSU reads r16-r23
            f = self.temp(1, mul=True)[0]
            self.op(f"mov r{f}, r{frac}")
            self.release(phase)
        out = self.temp(2)
        self.op(f"mulsu r{d_hi}, r{f}")
        self.op(f"movw r{out[0]}, r0")
        self.op(f"mul r{y1[0]}, r{f}")
        self.op(f"clr r{ZERO_OF_PRODUCT}")
        self.op(f"add r{out[0]}, r1")
        self.op(f"adc r{out[1]}, r{ZERO_OF_PRODUCT}")
        self.op(f"clr r{ZERO}")
        self.op(f"add r{out[0]}, r{y0[0]}")
        self.op(f"adc r{out[1]}, r{y0[1]}")
        self.define(i, out, [])

    _sin = _periodic
    _cos = _periodic

    def _negate(self, i, n):
        w = n.fmt.w // 8
        x = self.operand(n.args[0], 0, w)
        regs, pairs = self.owned(w)
        for r in regs:
            self.op(f"clr r{r}")
        for k, r in enumerate(regs):
            self.op(f"{'sub' if k == 0 else 'sbc'} r{r}, r{x[k]}")
        self.result(i, n, regs, pairs)

    _neg = _negate

    def _scale(self, i, n):
        if n.sign < 0:
            self._negate(i, n)

    def _sat(self, i, n):
        port = self.store_only(i, n)
        if port is not None:
            self.saturated_store(port, self.value(n.args[0]), n.lo_q, n.hi_q)
            return
        x = self.operand(n.args[0], 0, 4)
        regs, pairs = self.work_copy(x, 4)
        if n.post > 0:   # clamp first, in the source's units, so the left shift cannot overflow
            self.clamp(regs, n.lo_q >> n.post, -((-n.hi_q) >> n.post))
        if n.post < 0 and n.rounding == "nearest":
            self.add_half(regs, -n.post)
        if n.post:
            moved, moved_pairs = self.work_copy(self.shifted(regs, n.post, 4), 4)
            self.regs.give(pairs)
            regs, pairs = moved, moved_pairs
        self.clamp(regs, n.lo_q, n.hi_q)
        self.define(i, regs[: n.fmt.w // 8], pairs)

    def store_only(self, i: int, n: FNode) -> tuple[int, int] | None:
        """The output port of a saturation that is only stored, and may be stored now, in its
        argument's format (then `saturated_store`); else None."""
        ports = [port for port, node in self.p.outputs.items() if self.root(node) == i]
        if n.post != 0 or len(ports) != 1 or ports[0] not in self.pending or self.ready[ports[0]] > i:
            return None
        if any(i in m.args for m in self.p.nodes) or self.p.nodes[self.root(n.args[0])].fmt.w != 32:
            return None
        return ports[0]

    def saturated_store(self, port: tuple[int, int], regs: list[int], lo: int, hi: int) -> None:
        """Store min(max(regs, lo), hi) to the port's field without a copy of regs; a bound is
        stored as its bytes (through r27, or r1 for 0). Inside, where the top byte lies
        strictly between those of lo and hi, one unsigned compare of it branches to the store
        of regs (`inside_by_top_byte`); a top byte on a bound's compares the whole value with
        that bound, unless the bound's lower bytes are all 0 or all 1 (whole multiples of the
        top byte's step: program.aligned_saturation): then the top byte has decided it. Bounds
        that differ in the top byte alone, on both sides of 0, are one store whose top byte the
        sign picks (`store_bound_by_sign`)."""
        base, offset, nbytes = self.layout.outputs[port]
        if nbytes != len(regs):
            raise AsmUnsupported(f"output {port}: field width differs from its format")
        self.pending.remove(port)
        low, keep, done = self.new_label(), self.new_label(), self.new_label()
        top, shift = regs[-1], 8 * (nbytes - 1)
        # a bound whose lower bytes are all 0 or all 1 is decided by the top byte: x <= lo (which
        # stores lo either way) is top < lo_top, or top <= lo_top; x >= hi the same way up
        lo_top, hi_top, lower = lo >> shift, hi >> shift, (1 << shift) - 1
        lo_whole, hi_whole = (lo & lower) in (0, lower), (hi & lower) in (0, lower)
        inside = (lo_top + ((lo & lower) != 0), hi_top - ((hi & lower) != lower))
        by_top = inside[0] <= inside[1]
        by_sign = inside[0] <= 0 <= inside[1] + 1   # outside, the sign tells the side
        if inside[1] - inside[0] >= 255:   # every top byte is inside: nothing to saturate
            self.store(base, offset, regs)
            self.stored(port, base, offset)
            return
        if by_top:
            self.inside_by_top_byte(top, inside, keep)
        if by_top and by_sign and lo_whole and hi_whole and lo & lower == hi & lower:
            self.store_bound_by_sign(base, offset, nbytes, top, lo, hi)   # one store for both
        else:
            if by_top and by_sign:
                self.op(f"tst r{top}")
                self.op(f"brmi {low}f", "below lo's top byte")
            elif by_top:
                self.byte_compare(top, inside[0], "brlt", low, "below lo's top byte")
            else:
                self.compare(regs, lo)
                self.op(f"brlt {low}f", f"< {lo}")
            if not (by_top and hi_whole):
                self.compare(regs, hi + 1)
                self.op(f"brlt {keep}f", f"<= {hi}")
            self.store_const(base, offset, hi, nbytes)
            self.op(f"rjmp {done}f")
            self.op(f"{low}:")
            if by_top and not lo_whole:
                self.compare(regs, lo)
                self.op(f"brge {keep}f", f">= {lo}")
            self.store_const(base, offset, lo, nbytes)
        self.op(f"rjmp {done}f")
        self.op(f"{keep}:")
        self.store(base, offset, regs)
        self.op(f"{done}:")
        self.stored(port, base, offset)

    def store_bound_by_sign(self, base: str, offset: int, nbytes: int, top: int, lo: int, hi: int) -> None:
        """Store the bound on x's side where lo and hi differ in the top byte alone: their
        lower bytes, then hi's top byte or, if x (top byte in top) is negative, lo's."""
        self.store_const(base, offset, lo, nbytes - 1)
        self.op(f"ldi r{SCRATCH}, {(hi >> 8 * (nbytes - 1)) & 0xFF}")
        self.op(f"sbrc r{top}, 7", "x < 0: lo")
        self.op(f"ldi r{SCRATCH}, {(lo >> 8 * (nbytes - 1)) & 0xFF}")
        self.store(base, offset + nbytes - 1, [SCRATCH])

    def inside_by_top_byte(self, top: int, inside: tuple[int, int], label: int) -> None:
        """Branch to label if the signed byte in top is in [inside[0], inside[1]]: one unsigned
        compare of top - inside[0] (in r27) with the interval's length."""
        self.op(f"mov r{SCRATCH}, r{top}")
        self.op(f"subi r{SCRATCH}, {inside[0] & 0xFF}")
        self.op(f"cpi r{SCRATCH}, {inside[1] - inside[0] + 1}")
        self.op(f"brlo {label}f", "inside by the top byte")

    def store_const(self, base: str, offset: int, q: int, nbytes: int) -> None:
        p, held = self.pointer(base, offset, nbytes), None
        for k, b in enumerate(_bytes(q, nbytes)):
            if b and b != held:
                self.op(f"ldi r{SCRATCH}, {b}")
                held = b
            self.op(f"std {p}+{offset + k}, r{SCRATCH if b else ZERO}")

    # ------------------------------------------------------------ the step
    def stored(self, port: tuple[int, int], base: str, offset: int) -> None:
        """Bookkeeping after the store of an output: its name, and the profile's marker."""
        self.stores.append(self.layout.names.get((base, offset), f"{base}+{offset}"))
        if self.marker is not None:   # a profile: GPIOR0 (I/O 0x1E) after each store
            self.op(f"ldi r{SCRATCH}, {self.marker + len(self.stores)}")
            self.op(f"out 0x1e, r{SCRATCH}", f"marker: until {self.stores[-1]}")

    def flush_stores(self, upto: int) -> None:
        while self.pending and self.ready[self.pending[0]] <= upto:
            port = self.pending.pop(0)
            node = self.root(self.p.outputs[port])
            base, offset, nbytes = self.layout.outputs[port]
            if nbytes != self.p.nodes[node].fmt.w // 8:
                raise AsmUnsupported(f"output {port}: field width differs from its format")
            regs = self.value(node)
            self.store(base, offset, regs)
            self.stored(port, base, offset)
            v = self.vals.get(node)
            if v is not None and base == "out":
                v.home = (base, offset)

    def end_node(self) -> None:
        self.regs.give(self.temps)
        self.temps, self.halves, self.pinned, self.staging = [], [], set(), set()

    def free_dead(self, t: int) -> None:
        for i in list(self.vals):
            if max(self.uses.get(i, [-1])) <= t:
                self.regs.give(self.vals.pop(i).pairs)
                self.spilled.pop(i, None)

    def body(self) -> list[str]:
        for i, n in enumerate(self.p.nodes):
            self.now = i
            if i not in self.fused:   # (a node another emitted with its own: clamp_pair)
                if n.kind not in ("state", "in", "const") and not (n.kind == "scale" and n.sign > 0):
                    self.op("", f"t{self.names[i]} = {n.kind} {n.prim} {n.fmt.describe()}".replace("  ", " "))
                getattr(self, f"_{n.kind}")(i, n)
            self.end_node()
            self.flush_stores(i)
            self.end_node()
            self.free_dead(i)
        self.flush_stores(10**9)
        return self.lines


def early_saturation(program: FixedProgram, aliases: Mapping[tuple[int, int], tuple[int, int]],
                     after_last_use: bool = False) -> tuple[FixedProgram, tuple[int, ...]]:
    """The same program with each saturation of a stored state moved up to just after its
    argument and the last read of the state field it overwrites, where the argument is still
    in registers (the lever arm's x3 = sat(xh3) otherwise reads xh3 back from memory at the
    end); after_last_use: after the argument's last other use instead, where the saturation
    may overwrite it rather than copy it. Same integers: a node's value depends only on its
    arguments. Also returns, for each new position, the node's position in `program` (its
    name t<k> in the C)."""
    last = last_reads(program)
    users: dict[int, int] = {}
    for n in program.nodes:
        for a in n.args:
            users[a] = users.get(a, 0) + 1
    order = list(range(len(program.nodes)))
    for port, node in program.outputs.items():
        n = program.nodes[node]
        if n.kind != "sat" or port not in aliases or users.get(node, 0):
            continue
        arg = n.args[0]
        if after_last_use:
            arg = max([k for k, m in enumerate(program.nodes) if arg in m.args and k != node], default=arg)
        after = max(arg, last.get(aliases[port], -1))
        order.remove(node)
        order.insert(order.index(after) + 1, node)
    return reordered(program, order), tuple(order)


def emit_step(program: FixedProgram, layout: Layout,
              aliases: Mapping[tuple[int, int], tuple[int, int]] | None = None,
              name: str = "kappa_step_q", marker: int | None = None) -> AsmStep:
    """The assembly of `name` (avr-gcc ABI: q, d in r24, r22; u returned).

    Every output in layout.outputs is stored as soon as it exists, but not before the last read
    of the input it overwrites (aliases: output -> input, as codegen.fixed.fixed_c.emit).
    marker: write marker, marker + 1, ... to GPIOR0 after the entry and after each store (a
    profile of where the cycles go; host.bench_avr_fixed.step_profile).
    Raises AsmUnsupported if the program needs what this back end does not emit.
    """
    aliases = aliases or {}
    best, chosen, error = None, None, None
    for late, keep_return in ((False, False), (True, False), (False, True), (True, True)):
        ordered, names = early_saturation(program, aliases, late)
        try:
            step, pairs = _fewest_pairs(ordered, layout, aliases, name, names, keep_return)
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
    for search_pairs in dict.fromkeys((pairs, MUL_PAIRS + OTHER_PAIRS)):
        order = improve_order(ordered, _ranked_with(layout, aliases, name, search_pairs, keep_return))
        moved, moved_names = reordered(ordered, order), tuple(names[k] for k in order)
        step, moved_pairs = _fewest_pairs(moved, layout, aliases, name, moved_names, keep_return)
        if step.rank < best.rank:
            best, chosen = step, (moved, moved_names, moved_pairs, keep_return)
    return best if marker is None else _emit(chosen[0], layout, aliases, name, marker, *chosen[1:])


def _ranked_with(layout: Layout, aliases, name: str, pairs: tuple[int, ...], keep_return: bool):
    """program -> rank of its step emitted with these pairs (math.inf where it cannot be)."""
    def cycles(program: FixedProgram) -> float:
        try:
            return _emit(program, layout, aliases, name, None, None, pairs, keep_return).rank
        except AsmUnsupported:
            return math.inf
    return cycles


def _fewest_pairs(program: FixedProgram, layout: Layout, aliases, name: str, names: tuple[int, ...],
                  keep_return: bool) -> tuple[AsmStep, tuple[int, ...]]:
    """The step emitted with fewer and fewer saved register pairs (a saved pair costs a PUSH and
    a POP per byte, a spill its loads and stores): the one with the fewest cycles, and its pairs.
    Raises AsmUnsupported if not even all pairs suffice."""
    best = None
    for k in range(len(OTHER_PAIRS)):
        pairs = MUL_PAIRS + OTHER_PAIRS[:len(OTHER_PAIRS) - k]
        try:
            step = _emit(program, layout, aliases, name, None, names, pairs, keep_return)
        except AsmUnsupported:
            if best is None:
                raise
            break
        if best is None or step.rank < best[0].rank:
            best = (step, pairs)
    return best


def _copy_in_order(dst: list[int], src: list[int]) -> bool:
    """Whether `_Emitter.copy` (byte 0 first) reads every source byte before it overwrites it."""
    written: set[int] = set()
    for d, s in zip(dst, src):
        if s in written:
            return False
        if d != s:
            written.add(d)
    return True


def _emit(program: FixedProgram, layout: Layout, aliases, name: str, marker: int | None,
          names: tuple[int, ...], pairs: tuple[int, ...], keep_return: bool = False) -> AsmStep:
    e = _Emitter(program, layout, list(layout.outputs), store_ready(program, aliases), marker, names, pairs,
                 keep_return)
    body = zero_once(peephole(e.body()), f"r{ZERO_OF_PRODUCT}")
    if marker is not None:
        body = [f"ldi r{SCRATCH}, {marker}", f"out 0x1e, r{SCRATCH}      ; marker: entry"] + body
    saved = sorted(e.regs.saved | {28, 29})
    offset, nbytes = layout.returns
    ret = [24, 25] if nbytes == 2 else [22, 23, 24, 25]
    lines = [f".global {name}", f".type {name}, @function", f"{name}:"]
    lines += [f"push r{r}" for r in saved]
    lines += ["movw r28, r24      ; Y = q", "movw r30, r22      ; Z = d"]
    lines += body + [""]
    kept = e.vals.get(e.returned)
    src = kept.regs[:len(ret)] if kept is not None else []
    if src and _copy_in_order(ret, src):   # still in registers: a copy, not a read back
        e.lines = []
        e.copy(ret, src)
        lines += e.lines or [""]
    else:
        lines += [f"ldd r{r}, Y+{offset + k}" for k, r in enumerate(ret)]
    lines[-1] += "      ; return u"
    lines += [f"pop r{r}" for r in reversed(saved)] + ["ret", f".size {name}, .-{name}"]
    result = tuple(f"r{r}" for r in ret)
    lines = drop_dead(compare_with_zero(drop_dead(lines, result), f"r{ZERO_OF_PRODUCT}"), result)
    lines = forward_copies(add_to_cleared(lines, result), result)
    return AsmStep(tuple(lines), tuple(e.stores))
