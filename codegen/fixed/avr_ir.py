"""The AVR step's instructions as data (codegen.fixed.avr_asm and the passes over its code).

An emitted step is a list of items: `Ins` (an instruction: opcode, operands, an optional
comment), `Label` (a local label `N:`, the target of the forward branches `Nf`), `Note` (a
comment line, e.g. the node a section computes), `Directive` (`.global f`, `f:`, `.size ...`).
What an instruction reads and writes, how many cycles it takes and whether it branches or
skips are properties of the instruction (`Ins.reads`, `Ins.writes`, `Ins.cycles`, `Ins.kind`),
from one table (`OPCODES`) written from the AVR instruction set manual for the ATmega328P:
the lowering builds items, the peephole passes, the liveness analysis and the cycle counts
(codegen.fixed.avr_peephole) read them, and nothing parses text back. `render` prints the
text that goes into the C file; `parse` reads such text (hand-written cases in the tests,
the lines of a generated file) into the same items.

Registers are integers 0-31; read and write sets are bit masks over the registers (bit r)
and the status register's flags (bits `SREG` + 0-7 for C Z N V S H T I): an instruction writes
the flags `OpSpec.flags` names, as the instruction set manual defines them (and the executor
codegen.fixed.avr_exec computes them), and reads those its result depends on (the carry of
ADC, the carry and Z of SBC and CPC, a branch's condition).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, NamedTuple, Union

#: the first flag's bit in the read / write masks (C; then Z N V S H T I, `FLAG_ORDER`)
SREG = 32
FLAG_ORDER = "CZNVSHTI"
#: every flag of the status register, and the status register's I/O address (IN / OUT)
FLAGS = 0xFF << SREG
SREG_IO = 0x3F
#: every register and every flag
EVERYTHING = (1 << 40) - 1


def mask(*regs: int) -> int:
    """The bit mask of registers regs."""
    m = 0
    for r in regs:
        m |= 1 << r
    return m


_POINTER_REGS = {"X": (26, 27), "Y": (28, 29), "Z": (30, 31)}


class Ptr(NamedTuple):
    """A pointer operand: X, Y or Z, with a displacement (LDD / STD) or a post-increment.
    (A named tuple: operands are hashed a few hundred thousand times per variant search.)"""

    base: str
    disp: int = 0
    post: bool = False

    @property
    def regs(self) -> tuple[int, int]:
        return _POINTER_REGS[self.base]


class Sym(NamedTuple):
    """The low or high byte of a symbol's address (`lo8(kappa_table_sin)`), an LDI immediate."""

    part: str   # "lo8" or "hi8"
    name: str


@dataclass(frozen=True, slots=True)
class OpSpec:
    """One opcode: operand forms, cycles (not taken / not skipped), the flags it sets, its kind.

    form: one letter per operand: r register, p register pair (even, MOVW), k immediate (or a
    Sym), b bit number, l label (forward: `Nf`), q pointer with displacement (Y+q, Z+q), P
    pointer (X, Z+ ...), a I/O address (printed in hex).
    kind: alu, move, load, store, multiply, branch, jump, skip, stack, io, return, call.
    """

    form: str
    cycles: int
    flags: str = ""   # SREG flags written (of I T H S V N Z C)
    kind: str = "alu"
    words: int = 1


#: the AVR subset the step's code may hold (ATmega328P cycle counts: AVRe+ core, 16-bit PC)
OPCODES: dict[str, OpSpec] = {
    **{op: OpSpec("rr", 1, "HSVNZC") for op in ("add", "adc", "sub", "sbc")},
    **{op: OpSpec("rr", 1, "SVNZ") for op in ("and", "or", "eor")},
    "cp": OpSpec("rr", 1, "HSVNZC"), "cpc": OpSpec("rr", 1, "HSVNZC"),
    "mov": OpSpec("rr", 1, kind="move"), "movw": OpSpec("pp", 1, kind="move"),
    "clr": OpSpec("r", 1, "SVNZ"), "tst": OpSpec("r", 1, "SVNZ"),
    "lsl": OpSpec("r", 1, "HSVNZC"), "rol": OpSpec("r", 1, "HSVNZC"),
    "lsr": OpSpec("r", 1, "SVNZC"), "ror": OpSpec("r", 1, "SVNZC"), "asr": OpSpec("r", 1, "SVNZC"),
    "neg": OpSpec("r", 1, "HSVNZC"), "com": OpSpec("r", 1, "SVNZC"),
    "inc": OpSpec("r", 1, "SVNZ"), "dec": OpSpec("r", 1, "SVNZ"), "swap": OpSpec("r", 1),
    "ldi": OpSpec("rk", 1, kind="move"),
    "cpi": OpSpec("rk", 1, "HSVNZC"), "subi": OpSpec("rk", 1, "HSVNZC"), "sbci": OpSpec("rk", 1, "HSVNZC"),
    "andi": OpSpec("rk", 1, "SVNZ"), "ori": OpSpec("rk", 1, "SVNZ"),
    "adiw": OpSpec("pk", 2, "SVNZC"), "sbiw": OpSpec("pk", 2, "SVNZC"),
    **{op: OpSpec("rr", 2, "ZC", kind="multiply") for op in ("mul", "muls", "mulsu")},
    "ldd": OpSpec("rq", 2, kind="load"), "ld": OpSpec("rP", 2, kind="load"), "lpm": OpSpec("rP", 3, kind="load"),
    "std": OpSpec("qr", 2, kind="store"), "st": OpSpec("Pr", 2, kind="store"),
    "push": OpSpec("r", 2, kind="stack"), "pop": OpSpec("r", 2, kind="stack"),
    "out": OpSpec("ar", 1, kind="io"), "in": OpSpec("ra", 1, kind="io"),
    **{op: OpSpec("l", 1, kind="branch") for op in ("breq", "brne", "brcs", "brcc", "brlo", "brsh", "brmi",
                                                    "brpl", "brlt", "brge", "brvs", "brvc")},
    "rjmp": OpSpec("l", 2, kind="jump"),
    "sbrc": OpSpec("rb", 1, kind="skip"), "sbrs": OpSpec("rb", 1, kind="skip"),
    "ret": OpSpec("", 4, kind="return"),
    "call": OpSpec("s", 4, kind="call", words=2), "rcall": OpSpec("s", 3, kind="call"),
}

#: kinds never removed as dead: memory, I/O, the stack and control flow
_KEPT_KINDS = frozenset({"store", "stack", "io", "return", "jump", "call", "branch", "skip"})
#: the comment that marks a branch taken only where a unit factor is not 1 (`Ins.not_one`) in
#: text: `render` prints it, `parse` reads the flag back from it
NOT_ONE = "the factor is not exactly 1"


class Ins:
    """One instruction. comment: printed after it (at column 24, or after 6 spaces if tight);
    not_one: a branch taken only where a unit factor (kappa_w) is not exactly 1, which the
    worst case at the default tunables never takes (`AsmStep.rank`).

    reads, writes: masks of the registers and SREG it reads and writes (`effects`); named: of
    the registers it names as operands (a pair by its first); kind and cycles: from `OPCODES`. Immutable by convention (the passes build new ones); computed once
    here, since the variant search emits and analyses a few hundred thousand instructions."""

    __slots__ = ("op", "args", "comment", "tight", "not_one", "kind", "cycles", "reads", "writes", "named")

    def __init__(self, op: str, args: tuple = (), comment: str = "", tight: bool = False,
                 not_one: bool = False) -> None:
        spec = OPCODES.get(op)
        if spec is None:
            raise ValueError(f"{op!r} is not an opcode of the step's subset (avr_ir.OPCODES)")
        self.op, self.args, self.comment, self.tight, self.not_one = op, args, comment, tight, not_one
        self.kind, self.cycles = spec.kind, spec.cycles
        self.reads, self.writes = effects(op, args)
        self.named = mask(*(x for k, x in zip(spec.form, args) if k in "rp"))   # registers printed as operands

    def _key(self) -> tuple:
        return (self.op, self.args, self.comment, self.tight, self.not_one)

    def __eq__(self, other) -> bool:
        return isinstance(other, Ins) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        extra = "".join(f", {k}={getattr(self, k)!r}" for k in ("comment", "tight", "not_one") if getattr(self, k))
        return f"Ins({self.op!r}, {self.args!r}{extra})"

    @property
    def spec(self) -> OpSpec:
        return OPCODES[self.op]

    @property
    def target(self) -> int:
        """The label a branch or RJMP goes to."""
        return self.args[-1]

    @property
    def removable(self) -> bool:
        """Whether the dead-code pass may drop it (not memory, I/O, stack or control flow)."""
        return self.kind not in _KEPT_KINDS

    def with_args(self, *args) -> "Ins":
        """The same instruction with other operands (its comment kept)."""
        return Ins(self.op, tuple(args), self.comment, self.tight, self.not_one)

    def with_comment(self, comment: str, tight: bool = False) -> "Ins":
        return Ins(self.op, self.args, comment, tight, self.not_one)


@dataclass(frozen=True, slots=True)
class Label:
    """A local label `n:`; branches go forward to the next one of that number (`nf`)."""

    n: int


@dataclass(frozen=True, slots=True)
class Note:
    """A line that is only a comment (empty text: an empty line). node: the program node whose
    code follows (its position in the program the C step prints, whatever order the assembly
    computes the nodes in: the k of its name t<k>); event: what the
    register allocation did there ("spill": a value waits in a free field, "evict": a stored
    value leaves the registers, "restore": values are read back before two paths join)."""

    text: str = ""
    tight: bool = False
    node: int | None = None
    event: str = ""


@dataclass(frozen=True, slots=True)
class Directive:
    """An assembler line passed through as it is: `.global f`, `f:`, `.size f, .-f`."""

    text: str


Item = Union[Ins, Label, Note, Directive]


# ------------------------------------------------------------------ reads and writes
_EFFECTS: dict[tuple, tuple[int, int]] = {}
_FLAG_READS = {"adc": "C", "sbc": "CZ", "rol": "C", "ror": "C", "cpc": "CZ", "sbci": "CZ",
               "breq": "Z", "brne": "Z", "brcs": "C", "brlo": "C", "brcc": "C", "brsh": "C", "brmi": "N",
               "brpl": "N", "brlt": "S", "brge": "S", "brvs": "V", "brvc": "V"}


def flag_mask(flags: str) -> int:
    """The mask of SREG flags named by their letters (C Z N V S H T I)."""
    return sum(1 << (SREG + FLAG_ORDER.index(f)) for f in set(flags))


def effects(op: str, args: tuple) -> tuple[int, int]:
    """(reads, writes) of an instruction as masks (registers, SREG flags); cached per operands."""
    key = (op, args)
    known = _EFFECTS.get(key)
    if known is None:
        reads, writes = _registers(op, args)
        spec = OPCODES[op]
        reads |= flag_mask(_FLAG_READS.get(op, ""))
        writes |= flag_mask(spec.flags)
        if op == "out" and args[0] == SREG_IO:
            writes |= FLAGS
        if op == "in" and args[1] == SREG_IO:
            reads |= FLAGS
        if spec.kind == "call":
            reads, writes = EVERYTHING, EVERYTHING
        known = _EFFECTS[key] = (reads, writes)
    return known


def _pair(r: int) -> int:
    return 3 << r


def _registers(op: str, args: tuple) -> tuple[int, int]:
    """The registers an instruction reads and writes (its flags: `effects`)."""
    kind = OPCODES[op].kind
    if op == "mov":
        return 1 << args[1], 1 << args[0]
    if op == "movw":
        return _pair(args[1]), _pair(args[0])
    if op in ("ldi", "clr", "pop", "in"):   # (CLR is EOR Rd, Rd, but does not depend on Rd)
        return 0, 1 << args[0]
    if op in ("add", "adc", "sub", "sbc", "and", "or", "eor"):
        return mask(*args), 1 << args[0]
    if op in ("cp", "cpc"):
        return mask(*args), 0
    if op in ("cpi", "tst", "sbrc", "sbrs"):
        return 1 << args[0], 0
    if op in ("adiw", "sbiw"):
        return _pair(args[0]), _pair(args[0])
    if kind == "alu":   # one register, changed in place (with an immediate or not)
        return 1 << args[0], 1 << args[0]
    if kind == "multiply":
        return mask(*args), mask(0, 1)
    if kind == "load":
        ptr = mask(*args[1].regs)
        return ptr, (1 << args[0]) | (ptr if args[1].post else 0)
    if kind == "store":
        ptr = mask(*args[0].regs)
        return ptr | (1 << args[1]), ptr if args[0].post else 0
    if op in ("push", "out"):
        return 1 << args[-1], 0
    return 0, 0   # branches, jumps, the return (their flags: `effects`)


# ------------------------------------------------------------------ text
def _operand(kind: str, x, op: str) -> str:
    if kind in "rp":
        return f"r{x}"
    if kind == "l":
        return f"{x}f"
    if kind == "a":
        return f"0x{x:02x}"
    if kind == "q":
        return f"{x.base}+{x.disp}"
    if kind == "P":
        return x.base + ("+" if x.post else "")
    if isinstance(x, Sym):
        return f"{x.part}({x.name})"
    return str(x)


def code(ins: Ins) -> str:
    """The instruction without its comment: `ldd r18, Y+3`."""
    form = OPCODES[ins.op].form
    if not ins.args:
        return ins.op
    return f"{ins.op} {', '.join(_operand(k, x, ins.op) for k, x in zip(form, ins.args))}"


def render(item: Item) -> str:
    """The line of an item as it goes into the C file's assembly."""
    if isinstance(item, Ins):
        text = code(item)
        if not item.comment:
            return text
        return f"{text}      ; {item.comment}" if item.tight else f"{text:<24}; {item.comment}"
    if isinstance(item, Label):
        return f"{item.n}:"
    if isinstance(item, Note):
        if not item.text:
            return ""
        return f"      ; {item.text}" if item.tight else f"{'':<24}; {item.text}"
    return item.text


def render_all(items: Iterable[Item]) -> tuple[str, ...]:
    return tuple(render(x) for x in items)


class ParseError(ValueError):
    """A line that is not an instruction of `OPCODES`, a label, a comment or a directive."""


def _parse_operand(kind: str, text: str, line: str):
    try:
        if kind in "rp":
            if not (text.startswith("r") and text[1:].isdigit() and 0 <= int(text[1:]) < 32):
                raise ValueError
            return int(text[1:])
        if kind == "l":
            if not text.endswith("f") or not text[:-1].isdigit():
                raise ParseError(f"{line!r} does not branch forward to a local label")
            return int(text[:-1])
        if kind == "q":
            base, _, disp = text.partition("+")
            if base not in ("Y", "Z") or not disp.isdigit():
                raise ValueError
            return Ptr(base, int(disp))
        if kind == "P":
            if text.rstrip("+") not in ("X", "Y", "Z") or text.count("+") > 1:
                raise ValueError
            return Ptr(text.rstrip("+"), 0, text.endswith("+"))
        if kind == "s":
            return text
        if text.startswith(("lo8(", "hi8(")) and text.endswith(")"):
            return Sym(text[:3], text[4:-1])
        return int(text, 0)
    except ParseError:
        raise
    except ValueError:
        raise ParseError(f"{line!r}: operand {text!r} is not a {kind!r} operand") from None


def parse_line(line: str) -> Item:
    """The item of one line of text (see `render`); raises ParseError for anything else."""
    code_part, semi, comment = line.partition(";")
    text = code_part.strip()
    comment = comment.strip()
    tight = bool(semi) and code_part != f"{text:<24}"   # (`render`: column 24, or 6 spaces)
    if not text:
        return Note(comment, tight=tight)
    if text.endswith(":"):
        name = text[:-1]
        return Label(int(name)) if name.isdigit() else Directive(text)
    if text.startswith("."):
        return Directive(line.strip())
    op, _, rest = text.partition(" ")
    spec = OPCODES.get(op)
    if spec is None:
        raise ParseError(f"{line!r}: {op!r} is not an opcode of the step's subset (avr_ir.OPCODES)")
    parts = [x.strip() for x in rest.split(",")] if rest.strip() else []
    form = spec.form
    if len(parts) != len(form):
        raise ParseError(f"{line!r}: {op} takes {len(form)} operand(s)")
    args = tuple(_parse_operand(k, x, line) for k, x in zip(form, parts))
    return Ins(op, args, comment, tight, not_one=spec.kind == "branch" and comment == NOT_ONE)


def parse(lines: Iterable[str]) -> list[Item]:
    """Items of text lines (as `render` prints them, or written by hand)."""
    return [parse_line(line) for line in lines]
