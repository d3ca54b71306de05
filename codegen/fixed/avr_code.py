"""The instruction sequences the AVR step is built from, on registers already chosen.

`Code` collects the items of one function (codegen.fixed.avr_ir) and emits the fixed
sequences of the lowering: loads and stores of fields, copies, constants, bit shifts, sign
bytes, additions of constants, compares and clamps, the product sequences of
codegen.fixed.primitives. Nothing here chooses a register: codegen.fixed.avr_regs does, and
codegen.fixed.avr_lower decides what to compute.

Register conventions (avr-gcc ABI; codegen.fixed.avr_asm's docstring has the whole picture):
r1 is zero where an instruction reads it (`ZERO`), r26 the zero of the product sequences while
r1 holds a product's high byte, r27 the scratch register of immediates (LDI needs r16-r31).
"""

from __future__ import annotations

from functools import lru_cache

from kappa.codegen.fixed.avr_ir import Ins, Item, Label, Note, Ptr, Sym

ZERO = 1  # r1 reads as 0 outside the product sequences
ZERO_OF_PRODUCT = 26  # r26: the zero a product sequence uses while r1 holds its high byte
SCRATCH = 27  # r27: immediates (LDI needs r16-r31)


class AsmUnsupported(Exception):
    """The program needs something this back end does not emit (the C step is used instead)."""


def byte_values(x: int, n: int) -> list[int]:
    """The n bytes of integer x, least significant first (two's complement)."""
    return [(x >> (8 * k)) & 0xFF for k in range(n)]


def pointer(base: str, offset: int, nbytes: int) -> str:
    """The pointer that reaches a field: Z for d, Y for the parts of kappa_q_t (LDD / STD reach
    64 bytes)."""
    if offset + nbytes > 64:
        raise AsmUnsupported(f"field at offset {offset} is out of LDD/STD reach")
    return "Z" if base == "d" else "Y"


#: the comment-free instructions made so far (the variant search emits the same ones often)
_PLAIN: dict[tuple, Ins] = {}


@lru_cache(maxsize=None)
def _template(line: str) -> tuple[str, tuple[str, ...]]:
    op, _, rest = line.partition(" ")
    return op, tuple(a.strip() for a in rest.split(",")) if rest else ()


class Code:
    """The items of one function, in order, and its local label numbers."""

    def __init__(self) -> None:
        self.items: list[Item] = []
        self.label = 0

    def op(self, op: str, *args, comment: str = "", not_one: bool = False) -> None:
        if comment or not_one:
            self.items.append(Ins(op, args, comment, False, not_one))
            return
        ins = _PLAIN.get((op, args))   # instructions are immutable: one object per kind
        if ins is None:
            ins = _PLAIN[(op, args)] = Ins(op, args)
        self.items.append(ins)

    def note(self, text: str, node: int | None = None, event: str = "") -> None:
        self.items.append(Note(text, node=node, event=event))

    def new_label(self) -> int:
        self.label += 1
        return self.label

    def place(self, label: int) -> None:
        self.items.append(Label(label))

    # ------------------------------------------------------------ moves
    def load(self, base: str, offset: int, regs: list[int]) -> list[int]:
        p = pointer(base, offset, len(regs))
        for k, r in enumerate(regs):
            self.op("ldd", r, Ptr(p, offset + k))
        return regs

    def store(self, base: str, offset: int, regs: list[int]) -> None:
        p = pointer(base, offset, len(regs))
        for k, r in enumerate(regs):
            self.op("std", Ptr(p, offset + k), r)

    def store_const(self, base: str, offset: int, q: int, nbytes: int) -> None:
        p, held = pointer(base, offset, nbytes), None
        for k, b in enumerate(byte_values(q, nbytes)):
            if b and b != held:
                self.op("ldi", SCRATCH, b)
                held = b
            self.op("std", Ptr(p, offset + k), SCRATCH if b else ZERO)

    def copy(self, dst: list[int], src: list[int]) -> None:
        """dst = src byte by byte (byte 0 first; MOVW where both are aligned pairs)."""
        k = 0
        while k < len(dst):
            if (k + 1 < len(dst) and dst[k] % 2 == 0 and dst[k + 1] == dst[k] + 1 and src[k] % 2 == 0
                    and src[k + 1] == src[k] + 1 and src[k] != ZERO):
                if dst[k] != src[k]:
                    self.op("movw", dst[k], src[k])
                k += 2
                continue
            if src[k] == ZERO:
                self.op("clr", dst[k])
            elif dst[k] != src[k]:
                self.op("mov", dst[k], src[k])
            k += 1

    def set_const(self, dst: list[int], q: int) -> None:
        for r, b in zip(dst, byte_values(q, len(dst))):
            if b == 0:
                self.op("clr", r)
            elif r >= 16:
                self.op("ldi", r, b)
            else:
                self.op("ldi", SCRATCH, b)
                self.op("mov", r, SCRATCH)

    # ------------------------------------------------------------ arithmetic
    def shift_bits(self, regs: list[int], bits: int, left: bool) -> None:
        for _ in range(bits):
            if left:
                self.op("lsl", regs[0])
                for r in regs[1:]:
                    self.op("rol", r)
            else:
                self.op("asr", regs[-1])
                for r in reversed(regs[:-1]):
                    self.op("ror", r)

    def fill_sign(self, regs: list[int], of: int) -> None:
        """regs = 0x00 or 0xFF each, the sign of register of."""
        self.op("mov", regs[0], of)
        self.op("lsl", regs[0])
        self.op("sbc", regs[0], regs[0], comment="0xFF if negative")
        for r in regs[1:]:
            self.op("mov", r, regs[0])

    def add_const(self, regs: list[int], q: int, subtract: bool = False) -> None:
        """regs += q (or -= q); q's low zero bytes change nothing and carry nothing: skipped."""
        qbytes = byte_values(q, len(regs))
        first = next((k for k, b in enumerate(qbytes) if b), len(regs))
        for k in range(first, len(regs)):
            r, b, src = regs[k], qbytes[k], ZERO
            if b or k == first:
                self.op("ldi", SCRATCH, b)
                src = SCRATCH
            self.op((("sub" if k == first else "sbc") if subtract else ("add" if k == first else "adc")), r, src)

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
        self.op("lsl", regs[j], comment="its bit 7 rounds (the byte is dropped)")
        for r in regs[j + 1:]:
            self.op("adc", r, ZERO)

    # ------------------------------------------------------------ compares
    def compare(self, regs: list[int], y: list[int] | int, zero_flag: bool = False) -> None:
        """cp / cpc of regs with y (registers or an integer): then brlt / brge are signed. The
        low bytes where an integer y is 0 are not compared (x - 0 never borrows, so the carry,
        sign and overflow are those of the rest), unless zero_flag: Z (breq / brne) is wanted."""
        first = 0
        if isinstance(y, int) and not zero_flag:
            while first < len(regs) - 1 and byte_values(y, len(regs))[first] == 0:
                first += 1
        for k, r in enumerate(regs):
            if k < first:
                continue
            ins = "cp" if k == first else "cpc"
            if isinstance(y, int):
                b = byte_values(y, len(regs))[k]
                if b == 0:
                    self.op(ins, r, ZERO)
                elif k == first and r >= 16:
                    self.op("cpi", r, b)
                else:
                    self.op("ldi", SCRATCH, b)
                    self.op(ins, r, SCRATCH)
            else:
                self.op(ins, r, y[k])

    def byte_compare(self, top: int, v: int, branch: str, label: int, comment: str) -> None:
        """Compare the signed byte in top with v (-128..127) and `branch` (brlt / brge) to label."""
        if top >= 16:
            self.op("cpi", top, v & 0xFF)
        else:
            self.op("ldi", SCRATCH, v & 0xFF)
            self.op("cp", top, SCRATCH)
        self.op(branch, label, comment=comment)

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
            self.op("brge", other, comment=f">= {lo}")
            self.set_const(regs, lo)
            self.op("rjmp", done)
            self.place(other)
        self.compare(regs, hi + 1)   # here the value is at least lo
        self.op("brlt", done, comment=f"<= {hi}")
        self.set_const(regs, hi)
        if split:   # the top byte at or below lo's: below hi
            self.op("rjmp", done)
            self.place(other)
            self.compare(regs, lo)
            self.op("brge", done, comment=f">= {lo}")
            self.set_const(regs, lo)
        self.place(done)

    def inside_by_top_byte(self, top: int, inside: tuple[int, int], label: int) -> None:
        """Branch to label if the signed byte in top is in [inside[0], inside[1]]: one unsigned
        compare of top - inside[0] (in r27) with the interval's length."""
        self.op("mov", SCRATCH, top)
        self.op("subi", SCRATCH, inside[0] & 0xFF)
        self.op("cpi", SCRATCH, inside[1] - inside[0] + 1)
        self.op("brlo", label, comment="inside by the top byte")

    def store_bound_by_sign(self, base: str, offset: int, nbytes: int, top: int, lo: int, hi: int) -> None:
        """Store the bound on x's side where lo and hi differ in the top byte alone: their
        lower bytes, then hi's top byte or, if x (top byte in top) is negative, lo's."""
        self.store_const(base, offset, lo, nbytes - 1)
        self.op("ldi", SCRATCH, (hi >> 8 * (nbytes - 1)) & 0xFF)
        self.op("sbrc", top, 7, comment="x < 0: lo")
        self.op("ldi", SCRATCH, (lo >> 8 * (nbytes - 1)) & 0xFF)
        self.store(base, offset + nbytes - 1, [SCRATCH])

    # ------------------------------------------------------------ products
    def sequence(self, template, names: dict[str, int]) -> None:
        """A product sequence of codegen.fixed.primitives (operands named a0, b1, o2, z ...; r0
        and r1 as they are) on the registers `names` gives."""
        for line in template:
            op, operands = _template(line)
            self.op(op, *(names[a] if a in names else int(a[1:]) for a in operands))

    def table_address(self, table: str) -> None:
        """Z = the address of a table in flash (its low and high byte)."""
        self.op("ldi", 30, Sym("lo8", table))
        self.op("ldi", 31, Sym("hi8", table))
