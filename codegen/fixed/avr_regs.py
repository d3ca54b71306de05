"""Register allocation of the AVR step: which registers hold which node's value, and when.

A value stays in registers from its definition to its last use, where its registers become the
reading node's scratch (`Allocator.consumed`). Values live in register pairs (r2:3 ... r24:25);
MUL, MULS and MULSU read r16-r23, so a product's operands are staged there (`staged`) and a
value in the way moves out (`relocate`). Under pressure a value already stored to the output
struct leaves the registers and is read back when needed (`evict`); failing that it waits in a
field of out or s that is free meanwhile (`spill_slot`: an output not written yet, a state field
read for the last time). Inside the two paths of a branch nothing may move (`branching`), except
on a unit factor's product path, which may take stored values' registers and reads them back
before the paths join (`restoring`, codegen.fixed.avr_lower's `restore`).

Saved registers (r2-r17) cost a PUSH and a POP per byte: a free pair that costs none is taken
first (`Registers.take`), and the variant search (codegen.fixed.avr_variants) tries fewer pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

from kappa.codegen.fixed.avr_code import ZERO, AsmUnsupported, Code
from kappa.codegen.fixed.program import FixedProgram

MUL_PAIRS = (22, 18, 20, 16)
OTHER_PAIRS = (24, 14, 12, 10, 8, 6, 4, 2)
ALL_PAIRS = MUL_PAIRS + OTHER_PAIRS


@dataclass
class Value:
    """A node's value: the register of each byte (ZERO for a zero byte) and what it owns."""

    regs: list[int]
    pairs: list[int] = field(default_factory=list)
    home: tuple[str, int] | None = None  # where a stored copy lives (base, offset)


@dataclass(frozen=True)
class Memory:
    """A 32-bit product operand left in memory: each half is loaded when it is staged."""

    base: str
    offset: int

    def __getitem__(self, k: slice) -> "Memory":
        return Memory(self.base, self.offset + (k.start or 0))


class Registers:
    """Register pairs: which are free, which saved registers the step used."""

    def __init__(self, pairs=ALL_PAIRS) -> None:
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


def _pair_of(r: int) -> int:
    return r - r % 2


class Allocator:
    """The registers of one emission of a program: the live values, this node's temporaries,
    and the read-ahead (`uses`) the choices of what to evict are made from.

    program, layout: what is emitted (codegen.fixed.avr_asm.Layout); ready: output port ->
    the node after which it may be stored; pairs: the register pairs it may use; keep_return:
    the returned value is kept in registers to the end (then copied, not read back)."""

    def __init__(self, code: Code, program: FixedProgram, layout, ready: Mapping[tuple[int, int], int],
                 names: tuple[int, ...], pairs: tuple[int, ...] = ALL_PAIRS, keep_return: bool = False) -> None:
        self.code = code
        self.p = program
        self.layout = layout
        self.names = names
        self.regs = Registers(pairs)
        self.vals: dict[int, Value] = {}
        self.now = -1
        self.branching = False  # inside the two paths of a product with 1: nothing may move
        self.restoring: list[tuple[int, list[int], list[int]]] | None = None  # product path: `restore`
        self.pinned: set[int] = set()  # registers the current node reads: never evicted or moved
        self.staging: set[int] = set()  # pairs holding a copy of a product operand
        self.temps: list[int] = []  # pairs to give back after the current node
        self.halves: list[int] = []  # unused upper halves of single-byte temporaries
        self.alias: dict[int, int] = {}  # scale by +1: the node is its argument
        for i, n in enumerate(program.nodes):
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

    def root(self, i: int) -> int:
        return self.alias.get(i, i)

    def name(self, i: int) -> str:
        """Node i's name in comments: t<k>, k its position in the program the C prints."""
        return f"t{self.names[i]}"

    # ------------------------------------------------------------ taking pairs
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
                    self.code.op("movw", q, p, comment=f"{self.name(i)} makes room for a product")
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
        """Registers for nbytes that the caller keeps (a value's), and their pairs."""
        pairs = [self.take(avoid_mul=avoid_mul) for _ in range((nbytes + 1) // 2)]
        regs = [r for p in pairs for r in (p, p + 1)][:nbytes]
        return regs, pairs

    def free_mul(self) -> int:
        return sum(p in self.regs.free for p in MUL_PAIRS)

    # ------------------------------------------------------------ leaving the registers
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
            self.code.note(f"{self.name(i)} waits in {self.layout.names.get((base, offset), base)} until it is needed",
                           event="spill")
            self.code.store(base, offset, v.regs)
            self.spilled[i] = k
            v.home = (base, offset)
        else:
            self.code.note(f"{self.name(i)} leaves the registers (read back from its store)", event="evict")
        self.regs.give(v.pairs)
        v.pairs, v.regs = [], []

    def room_for_bound(self) -> None:
        """Two free pairs before a sign test, for the bound its branch loads (nothing may be
        evicted inside the branch)."""
        while len(self.regs.free) < 2 and self.evictable(False):
            self.evict(False)

    # ------------------------------------------------------------ values
    def load(self, base: str, offset: int, nbytes: int, mul: bool = False, into: list[int] | None = None) -> list[int]:
        """A field loaded into fresh temporaries (or into)."""
        return self.code.load(base, offset, into if into is not None else self.temp(nbytes, mul))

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

    def fresh(self, regs: list[int]) -> bool:
        """regs are distinct registers of this node's temporaries (may be changed in place)."""
        return (len(set(regs)) == len(regs) and ZERO not in regs
                and all(_pair_of(r) in self.temps for r in regs))

    def writable(self, regs: list[int]) -> list[int]:
        """regs, or a copy of them, that the caller may change in place."""
        if self.fresh(regs):
            return regs
        out = self.temp(len(regs))
        self.code.copy(out, regs)
        return out

    def sign_of(self, reg: int) -> int:
        """A register holding 0x00 or 0xFF, the sign of reg's bit 7."""
        if reg == ZERO:
            return ZERO
        s = self.temp(1)[0]
        self.code.fill_sign([s], reg)
        return s

    def extended(self, regs: list[int], nbytes: int) -> list[int]:
        """regs sign-extended (or cut) to nbytes."""
        if len(regs) >= nbytes:
            return regs[:nbytes]
        s = self.sign_of(regs[-1])
        return regs + [s] * (nbytes - len(regs))

    def define(self, i: int, regs: list[int], pairs: list[int]) -> None:
        """Node i's value is regs; it keeps the pairs regs lie in (from `pairs` or temps).

        A 16-bit value split over two pairs (after a byte shift) is first moved into one."""
        need = {_pair_of(r) for r in regs if r != ZERO}
        if len(regs) == 2 and len(need) == 2 and ZERO not in regs:
            q = self.temp(2)
            self.code.copy(q, regs)
            regs, need = q, {q[0]}
        self.halves = [h for h in self.halves if _pair_of(h) not in need]
        keep = [p for p in need if p in pairs or p in self.temps]
        for p in keep:
            if p in self.temps:
                self.temps.remove(p)
        for p in pairs:
            if p not in keep:
                self.regs.give([p])
        self.vals[i] = Value(list(regs), keep)

    def release(self, regs: list[int]) -> None:
        """Give back this node's temporaries among regs early: the next step may use them."""
        for p in sorted({_pair_of(r) for r in regs if r != ZERO}):
            if p in self.temps:
                self.temps.remove(p)
                self.halves = [h for h in self.halves if _pair_of(h) != p]
                self.regs.give([p])
        self.pinned -= set(regs)

    def end_node(self) -> None:
        """The current node is done: its temporaries go back."""
        self.regs.give(self.temps)
        self.temps, self.halves, self.pinned, self.staging = [], [], set(), set()

    def free_dead(self, t: int) -> None:
        """Values no node after t reads leave the registers."""
        for i in list(self.vals):
            if max(self.uses.get(i, [-1])) <= t:
                self.regs.give(self.vals.pop(i).pairs)
                self.spilled.pop(i, None)

    # ------------------------------------------------------------ product operands
    def staged(self, regs) -> list[int]:
        """regs (two bytes, a Memory half or an integer) in r16-r23, where MULS and MULSU
        read them."""
        if isinstance(regs, (Memory, int)):
            if isinstance(regs, int):
                out = self.temp(2, mul=True)
                self.code.set_const(out, regs)
            else:
                out = self.load(regs.base, regs.offset, 2, mul=True)
            self.pinned |= set(out)
            self.staging.add(out[0])
            return out
        if all(16 <= r <= 23 for r in regs):
            self.pinned |= set(regs)
            return regs
        out = self.temp(2, mul=True)
        self.code.copy(out, regs)
        self.pinned |= set(out)
        self.staging.add(out[0])
        return out

    def staged_byte(self, reg: int) -> list[int]:
        """One byte in r16-r23 (the factor a product multiplies alone), copied only if not there."""
        if 16 <= reg <= 23:
            self.pinned.add(reg)
            return [reg]
        out = self.temp(1, mul=True)
        self.code.op("mov", out[0], reg)
        self.pinned |= set(out)
        self.staging.add(_pair_of(out[0]))
        return out

    def unstage(self, regs: list[int]) -> None:
        """Give back a staging copy (`staged`) once its product is done."""
        p = _pair_of(regs[0])
        if p in self.staging:
            self.staging.discard(p)
            self.release(regs)
