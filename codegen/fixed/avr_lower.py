"""Lowering of a `FixedProgram` to AVR instructions, node by node (codegen.fixed.avr_asm).

`Lowering(program, layout, ready, ...).body()` returns the items of the step's body: each
node's code, opened by a `Note` naming the node, with the integer semantics of
codegen.fixed.program. Registers come from codegen.fixed.avr_regs, the fixed sequences from
codegen.fixed.avr_code; the products, the exactly-1 bypass and the tables are lowered in
codegen.fixed.avr_products. Here: the operands' alignment (a byte shift is renaming), sums and
differences, fmin / fmax and the fused clamp of the innovation limit and the torque clamp, the
state saturations (stored without a copy), negation, and the stores of the outputs.
"""

from __future__ import annotations

from typing import Mapping

from kappa.codegen.fixed import avr_products
from kappa.codegen.fixed.avr_code import SCRATCH, ZERO, AsmUnsupported, Code, byte_values
from kappa.codegen.fixed.avr_regs import ALL_PAIRS, Allocator
from kappa.codegen.fixed.fixed_c import headroom
from kappa.codegen.fixed.program import FixedProgram, FNode

SUPPORTED = ("state", "in", "const", "add", "sub", "fmin", "fmax", "mul", "scale", "neg", "sat", "sin", "cos",
             "tanh")


class Lowering:
    """One emission of a program: its code (`code`), its registers (`alloc`), the stores.

    order: the output ports in the order they are stored when ready; ready: port -> the node
    after which it may be stored (codegen.fixed.fixed_c.store_ready); marker: write marker + k
    to GPIOR0 after the k-th store (a profile); names: node -> k of its name t<k> in comments;
    pairs, keep_return: see codegen.fixed.avr_regs.Allocator."""

    def __init__(self, program: FixedProgram, layout, order: list[tuple[int, int]],
                 ready: Mapping[tuple[int, int], int], marker: int | None = None,
                 names: tuple[int, ...] | None = None, pairs: tuple[int, ...] = ALL_PAIRS,
                 keep_return: bool = False) -> None:
        self.p = program
        self.layout = layout
        self.names = names or tuple(range(len(program.nodes)))
        for i, n in enumerate(program.nodes):
            if n.kind not in SUPPORTED:
                raise AsmUnsupported(f"node {self.names[i]} ({n.kind}) has no AVR assembly here")
        self.code = Code()
        self.alloc = Allocator(self.code, program, layout, ready, self.names, pairs, keep_return)
        self.marker = marker
        self.stores: list[str] = []
        self.pending = sorted(order, key=lambda port: (ready[port], port))
        self.ready = ready
        self.fused: set[int] = set()  # nodes emitted with the one before (clamp_pair)
        self.tables: dict[str, tuple[int, ...]] = {}  # flash tables the code reads: name -> entries

    def root(self, i: int) -> int:
        return self.alloc.root(i)

    # ------------------------------------------------------------ operands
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
        a, code = self.alloc, self.code
        if s == 0:
            return a.extended(regs, nbytes)
        k, b = divmod(abs(s), 8)
        trick = b >= 5 and spare >= 8 - b
        if s > 0:
            x = a.extended(regs, nbytes)
            if k >= nbytes:
                return [ZERO] * nbytes
            if b == 0:
                return [ZERO] * k + x[:nbytes - k]
            if trick:   # (x << 8 (k + 1)) >> (8 - b): the byte below starts at zero
                if a.fresh(x[:nbytes - k - 1]):   # x's own registers, under a cleared one
                    w = a.temp(1) + x[:nbytes - k - 1]
                else:
                    w = a.temp(nbytes - k)
                    code.copy(w[1:], x[:nbytes - k - 1])
                code.op("clr", w[0])
                code.shift_bits(w, 8 - b, left=False)
            else:
                w = a.writable(x[:nbytes - k])
                code.shift_bits(w, b, left=True)
            return [ZERO] * k + w
        x = a.extended(regs, max(len(regs), nbytes))
        if k >= len(x):
            return a.extended([a.sign_of(x[-1])], nbytes)
        if b == 0:
            return a.extended(x[k:], nbytes)
        # the result's bytes come from x[k : k + nbytes + 1]: one byte above gives the bits in;
        # with that byte the trick needs no spare bits, and a sign byte made for it (3 cycles)
        # pays where it saves more bit steps than that
        above = len(x) > k + nbytes
        if b >= 5 and not trick and (above or (8 - b) * (nbytes + 1) + 3 < b * nbytes):
            if dst is not None:   # the sign byte above is made in dst, then shifted with it
                return self.shift_into(dst, x[k:k + nbytes + 1], 8 - b, sign_first=True, in_place=in_place)
            x, trick = a.extended(x, k + nbytes + 1), True
        if trick:   # (x << (8 - b)) >> 8 (k + 1): x has 8 - b spare bits, or a byte above
            if dst is not None:
                return self.shift_into(dst, x[k:k + nbytes + 1], 8 - b, sign_first=False, in_place=in_place)
            w = a.writable(x[k:k + nbytes + 1])
            code.shift_bits(w, 8 - b, left=True)
            return a.extended(w[1:], nbytes)
        w = a.writable(x[k:k + nbytes + 1])
        code.shift_bits(w, b, left=False)
        return a.extended(w, nbytes)

    def shift_into(self, dst: list[int], window: list[int], bits: int, sign_first: bool,
                   in_place: bool = False) -> list[int]:
        """dst = bytes 1.. of window << bits (the right-shift trick of `shifted`), the byte
        that falls off in the scratch register. Missing bytes of window above are its sign:
        made before the shift if sign_first (the bits come in from there), else after.
        in_place: window's registers may be changed: shifted where they are and then copied
        to dst but for the byte that falls off (one MOV less)."""
        code = self.code
        target = [SCRATCH] + dst
        n = min(len(window), len(target))
        if in_place and sign_first and ZERO not in window[:n] and len(set(window[:n])) == n:
            work = window[:n] + target[n:]
            if n < len(target):
                code.fill_sign(target[n:], window[n - 1])
            code.shift_bits(work, bits, left=True)
            code.copy(dst[:n - 1], work[1:n])
            return dst
        code.copy(target[:n], window[:n])
        if sign_first and n < len(target):
            code.fill_sign(target[n:], target[n - 1])
            n = len(target)
        code.shift_bits(target[:n], bits, left=True)
        if n < len(target):
            code.fill_sign(target[n:], target[n - 1])
        return dst

    def operand(self, i: int, s: int, nbytes: int, mul: bool = False) -> list[int] | int:
        """Node i aligned by s in nbytes: registers, or the integer if node i is a constant."""
        n = self.p.nodes[self.root(i)]
        if n.kind == "const":
            return n.q << s if s >= 0 else n.q >> -s
        spare = headroom(n, n.fmt.f, n.fmt.w)
        if nbytes * 8 > n.fmt.w:
            spare += nbytes * 8 - n.fmt.w
        return self.shifted(self.alloc.consumed(i, mul), s, nbytes, max(spare - s, 0) if s > 0 else spare)

    def result(self, i: int, n: FNode, work: list[int], pairs: list[int]) -> None:
        """Node i from its working value (owned registers): post shift, rounding, narrowing."""
        regs = work
        self.alloc.temps += pairs   # shifted in place; `define` keeps the pairs the result lies in
        pairs = []
        if n.post < 0 and n.rounding == "nearest":   # only the bytes the shift below reads
            self.code.add_half(regs[: (-n.post) // 8 + n.fmt.w // 8 + 1], -n.post)
        if n.post != 0:
            spare = headroom(n, n.work_f, n.work)
            if n.post < 0 and n.rounding == "nearest":
                spare = max(spare - 1, 0)
            regs = self.shifted(regs, n.post, n.fmt.w // 8, max(spare - n.post, 0) if n.post > 0 else spare)
        self.alloc.define(i, regs[: n.fmt.w // 8], pairs)

    def work_copy(self, x: list[int] | int, nbytes: int, keep: list[int] | int = ()) -> tuple[list[int], list[int]]:
        """Registers the node owns holding x: x's own if they are temporaries, else a copy.
        keep: registers the node still reads (the other operand), never taken for x."""
        a = self.alloc
        if not isinstance(x, int) and len(x) == nbytes and a.fresh(x):
            pairs = sorted({r - r % 2 for r in x})
            for p in pairs:
                a.temps.remove(p)
            return list(x), pairs
        spare = self.spare_halves(x, nbytes, [] if isinstance(keep, int) else keep)
        if spare is not None:   # zero bytes (of a byte shift) go to unused halves of x's pairs
            regs = list(x)
            for k in [k for k, r in enumerate(regs) if r == ZERO]:
                regs[k] = spare.pop()
                self.code.op("clr", regs[k])
                a.halves = [h for h in a.halves if h != regs[k]]
            pairs = sorted({r - r % 2 for r in regs})
            for p in pairs:
                a.temps.remove(p)
            return regs, pairs
        regs, pairs = a.owned(nbytes)
        if isinstance(x, int):
            self.code.set_const(regs, x)
        else:
            self.code.copy(regs, x)
        return regs, pairs

    def spare_halves(self, x: list[int] | int, nbytes: int, keep: list[int]) -> list[int] | None:
        """For x of this node's temporaries but for some zero bytes: the registers of x's pairs
        that x does not use, if there are enough for its zero bytes (else None)."""
        if isinstance(x, int) or len(x) != nbytes or ZERO not in x:
            return None
        used = [r for r in x if r != ZERO]
        if len(set(used)) != len(used) or not all(r - r % 2 in self.alloc.temps for r in used):
            return None
        spare = sorted({p + h for p in {r - r % 2 for r in used} for h in (0, 1)} - set(used) - set(keep))
        return spare if len(spare) >= nbytes - len(used) else None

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
                self.alloc.fresh(v) or self.spare_halves(v, w, [] if isinstance(other, int) else other) is not None)
        return own(y, x) and not own(x, y)

    # ------------------------------------------------------------ nodes
    def _nothing(self, i, n):
        pass  # read where used

    def _additive(self, i, n):
        regs, pairs, y = self.two_operands(n)
        w = n.work // 8
        if isinstance(y, int):
            self.code.add_const(regs, y, subtract=n.kind == "sub")
        else:
            carry = False   # adding the zero low bytes of a left-shifted y changes nothing
            for k in range(w):
                if y[k] == ZERO and not carry:
                    continue
                self.code.op(("add", "adc", "sub", "sbc")[carry + 2 * (n.kind == "sub")], regs[k], y[k])
                carry = True
        self.result(i, n, regs, pairs)

    def bound_by_sign(self, n: FNode) -> int | None:
        """The argument of fmax / fmin n that the sign of the other decides against: a bound
        never positive for fmax (x >= 0 is the maximum), never negative for fmin (x < 0 is the
        minimum); the torque clamp's u_lo <= 0 <= u_hi (eq. 21). None if neither is."""
        return self.sign_bound(n, -1 if n.kind == "fmax" else 1, constants=False)

    def _extremum(self, i, n):
        if self.clamp_pair(i, n):
            return
        w = n.work // 8
        keep = self.code.new_label()
        j = self.bound_by_sign(n)
        if j is None:
            regs, pairs, y = self.two_operands(n)
            if isinstance(y, int):   # most values are far from the bound: the top byte decides
                self.code.top_byte_test(regs[-1], y, w, "below" if n.kind == "fmin" else "above", keep)
        else:
            regs, pairs = self.work_copy(self.operand(n.args[1 - j], n.align[1 - j], w), w)
            y = self.bound_after_sign_test(n, j, regs[-1], keep)
        self.bound_unless(n.kind, regs, y, keep)
        self.alloc.branching = False
        self.code.place(keep)
        self.result(i, n, regs, pairs)

    def bound_unless(self, kind: str, regs: list[int], y: list[int] | int, keep: int) -> None:
        """fmin / fmax against the bound y: branch to keep where regs is on its side of y
        (below for fmin, at or above for fmax), else regs = y."""
        self.code.compare(regs, y)
        self.code.op("brlt" if kind == "fmin" else "brge", keep)
        if isinstance(y, int):
            self.code.set_const(regs, y)
        else:
            self.code.copy(regs, y)

    def bound_after_sign_test(self, n: FNode, j: int, top: int, keep: int) -> list[int]:
        """For fmax / fmin n with the bound argument j (`bound_by_sign`): branch to keep where
        the sign of the other (its top byte in top) decides, then load the bound, which only
        the other half of the values compares with. Leaves `branching` on (nothing may move
        until keep); returns the bound's registers."""
        self.alloc.room_for_bound()
        self.code.op("tst", top)
        self.code.op("brpl" if n.kind == "fmax" else "brmi", keep,
                     comment="x >= 0 >= the bound" if n.kind == "fmax" else "x < 0 <= the bound")
        self.alloc.branching = True
        return self.bound_operand(n, j)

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
        a, code = self.alloc, self.code
        k = next((k for k in range(i + 1, len(self.p.nodes)) if self.p.nodes[k].kind not in ("state", "in", "const")),
                 None)   # the next node that emits code
        if n.kind != "fmax" or n.post != 0 or k is None or a.uses.get(i) != [k]:
            return False
        m = self.p.nodes[k]
        lo_j, hi_j = self.sign_bound(n, -1), self.sign_bound(m, 1) if m.kind == "fmin" else None
        if (lo_j is None or hi_j is None or self.root(m.args[1 - hi_j]) != i or m.align[1 - hi_j] != 0
                or m.work != n.work or a.branching):
            return False
        w = n.work // 8
        regs, pairs = self.work_copy(self.operand(n.args[1 - lo_j], n.align[1 - lo_j], w), w)
        a.room_for_bound()
        negative, done = code.new_label(), code.new_label()
        code.op("tst", regs[-1])
        code.op("brmi", negative, comment=f"x < 0: only lo can bind ({a.name(k)} = fmin of it)")
        a.branching = True
        for node, j, label in ((m, hi_j, negative), (n, lo_j, done)):
            temps, halves = list(a.temps), list(a.halves)
            y = self.bound_operand(node, j)
            if isinstance(y, int):   # the top byte decides values far from the bound
                top = y >> (8 * (w - 1))
                if (node is m and top > 0) or (node is n and top < -1):
                    code.top_byte_test(regs[-1], y, w, "below" if node is m else "above", done)
            self.bound_unless(node.kind, regs, y, done)
            if node is m:
                code.op("rjmp", done)
            code.place(label)
            a.regs.give([p for p in a.temps if p not in temps])   # the other path's room
            a.temps, a.halves = temps, halves
        a.branching = False
        self.result(k, m, regs, pairs)
        self.fused.add(k)
        return True

    def bound_operand(self, n: FNode, j: int) -> list[int] | int:
        """Bound argument j of fmin / fmax n in the working width (a never negative bound of
        fmin: zero bytes above, no sign byte)."""
        w = n.work // 8
        b = self.p.nodes[self.root(n.args[j])]
        if b.kind != "const" and n.kind == "fmin" and n.align[j] == 0 and b.fmt.w // 8 < w:
            return self.alloc.value(n.args[j]) + [ZERO] * (w - b.fmt.w // 8)
        return self.operand(n.args[j], n.align[j], w)

    def _negate(self, i, n):
        w = n.fmt.w // 8
        x = self.operand(n.args[0], 0, w)
        regs, pairs = self.alloc.owned(w)
        for r in regs:
            self.code.op("clr", r)
        for k, r in enumerate(regs):
            self.code.op("sub" if k == 0 else "sbc", r, x[k])
        self.result(i, n, regs, pairs)

    def _scale(self, i, n):
        if n.sign < 0:
            self._negate(i, n)

    # ------------------------------------------------------------ saturations and stores
    def _sat(self, i, n):
        port = self.store_only(i, n)
        if port is not None:
            self.saturated_store(port, self.alloc.value(n.args[0]), n.lo_q, n.hi_q)
            return
        x = self.operand(n.args[0], 0, 4)
        regs, pairs = self.work_copy(x, 4)
        if n.post > 0:   # clamp first, in the source's units, so the left shift cannot overflow
            self.code.clamp(regs, n.lo_q >> n.post, -((-n.hi_q) >> n.post))
        if n.post < 0 and n.rounding == "nearest":
            self.code.add_half(regs, -n.post)
        if n.post:
            moved, moved_pairs = self.work_copy(self.shifted(regs, n.post, 4), 4)
            self.alloc.regs.give(pairs)
            regs, pairs = moved, moved_pairs
        self.code.clamp(regs, n.lo_q, n.hi_q)
        self.alloc.define(i, regs[: n.fmt.w // 8], pairs)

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
        code = self.code
        base, offset, nbytes = self.layout.outputs[port]
        if nbytes != len(regs):
            raise AsmUnsupported(f"output {port}: field width differs from its format")
        self.pending.remove(port)
        low, keep, done = code.new_label(), code.new_label(), code.new_label()
        top, shift = regs[-1], 8 * (nbytes - 1)
        # a bound whose lower bytes are all 0 or all 1 is decided by the top byte: x <= lo (which
        # stores lo either way) is top < lo_top, or top <= lo_top; x >= hi the same way up
        lo_top, hi_top, lower = lo >> shift, hi >> shift, (1 << shift) - 1
        lo_whole, hi_whole = (lo & lower) in (0, lower), (hi & lower) in (0, lower)
        inside = (lo_top + ((lo & lower) != 0), hi_top - ((hi & lower) != lower))
        by_top = inside[0] <= inside[1]
        by_sign = inside[0] <= 0 <= inside[1] + 1   # outside, the sign tells the side
        if inside[1] - inside[0] >= 255:   # every top byte is inside: nothing to saturate
            code.store(base, offset, regs)
            self.stored(port, base, offset)
            return
        if by_top:
            code.inside_by_top_byte(top, inside, keep)
        if by_top and by_sign and lo_whole and hi_whole and lo & lower == hi & lower:
            code.store_bound_by_sign(base, offset, nbytes, top, lo, hi)   # one store for both
        else:
            if by_top and by_sign:
                code.op("tst", top)
                code.op("brmi", low, comment="below lo's top byte")
            elif by_top:
                code.byte_compare(top, inside[0], "brlt", low, "below lo's top byte")
            else:
                code.compare(regs, lo)
                code.op("brlt", low, comment=f"< {lo}")
            if not (by_top and hi_whole):
                code.compare(regs, hi + 1)
                code.op("brlt", keep, comment=f"<= {hi}")
            code.store_const(base, offset, hi, nbytes)
            code.op("rjmp", done)
            code.place(low)
            if by_top and not lo_whole:
                code.compare(regs, lo)
                code.op("brge", keep, comment=f">= {lo}")
            code.store_const(base, offset, lo, nbytes)
        code.op("rjmp", done)
        code.place(keep)
        code.store(base, offset, regs)
        code.place(done)
        self.stored(port, base, offset)

    def stored(self, port: tuple[int, int], base: str, offset: int) -> None:
        """Bookkeeping after the store of an output: its name, and the profile's marker."""
        self.stores.append(self.layout.names.get((base, offset), f"{base}+{offset}"))
        if self.marker is not None:   # a profile: GPIOR0 (I/O 0x1E) after each store
            self.code.op("ldi", SCRATCH, self.marker + len(self.stores))
            self.code.op("out", 0x1E, SCRATCH, comment=f"marker: until {self.stores[-1]}")

    def flush_stores(self, upto: int) -> None:
        """Store every pending output that is ready after node upto."""
        while self.pending and self.ready[self.pending[0]] <= upto:
            port = self.pending.pop(0)
            node = self.root(self.p.outputs[port])
            base, offset, nbytes = self.layout.outputs[port]
            if nbytes != self.p.nodes[node].fmt.w // 8:
                raise AsmUnsupported(f"output {port}: field width differs from its format")
            regs = self.alloc.value(node)
            self.code.store(base, offset, regs)
            self.stored(port, base, offset)
            v = self.alloc.vals.get(node)
            if v is not None and base == "out":
                v.home = (base, offset)

    # ------------------------------------------------------------ the body
    def body(self) -> list:
        """The items of every node and store, in program order."""
        handlers = {"state": self._nothing, "in": self._nothing, "const": self._nothing,
                    "add": self._additive, "sub": self._additive, "fmin": self._extremum, "fmax": self._extremum,
                    "neg": self._negate, "scale": self._scale, "sat": self._sat,
                    "mul": lambda i, n: avr_products.lower_mul(self, i, n),
                    "sin": lambda i, n: avr_products.lower_periodic(self, i, n),
                    "cos": lambda i, n: avr_products.lower_periodic(self, i, n),
                    "tanh": lambda i, n: avr_products.lower_tanh(self, i, n)}
        a = self.alloc
        for i, n in enumerate(self.p.nodes):
            a.now = i
            if i not in self.fused:   # (a node another emitted with its own: clamp_pair)
                if n.kind not in ("state", "in", "const") and not (n.kind == "scale" and n.sign > 0):
                    self.code.note(f"{a.name(i)} = {n.kind} {n.prim} {n.fmt.describe()}".replace("  ", " "),
                                   node=a.names[i], event="node")
                handlers[n.kind](i, n)
            a.end_node()
            self.flush_stores(i)
            a.end_node()
            a.free_dead(i)
        self.flush_stores(10**9)
        return self.code.items


__all__ = ["Lowering", "SUPPORTED", "byte_values"]
