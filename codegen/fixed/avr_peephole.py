"""Peephole clean-up of the fixed step's AVR assembly (codegen.fixed.avr_asm).

The node-by-node lowering clears r26 (the zero a product sequence uses) and r1 (avr-gcc's zero
register, which MUL overwrites) after every product, since it cannot see what follows. Two
passes over the straight-line text (`peephole`) remove the clears nothing needs; a label,
branch or return ends what a pass assumes. Interrupt handlers do not rely on r1 on entry
(avr-gcc's ISR prologue clears it), and the step returns with r1 cleared.

`zero_once` replaces the clears of r26 by one at the entry when nothing else writes r26.

`drop_dead` then removes, over the whole function, every instruction whose results no path
reads (a liveness pass over registers and the status flags; the step's branches all go
forward), and `forward_copies` computes a value that is made only to be copied in the copy's
register (the MOV goes). A skip (SBRC, SBRS) makes the next instruction conditional: both
passes and the cycle counts treat it so.

`static_cycles` and `path_cycles` count the result by the datasheet: every instruction once,
or along the shortest and the longest path.
"""

from __future__ import annotations

from functools import lru_cache


def _operands(line: str) -> tuple[str, list[str]]:
    op, args = _parsed(line)
    return op, list(args)


@lru_cache(maxsize=4096)
def _parsed(line: str) -> tuple[str, tuple[str, ...]]:
    """(mnemonic, operands) of a line; the emitter's variants repeat most lines, so cached."""
    code = line.split(";")[0].strip()
    if not code or code.endswith(":") or code.startswith("."):
        return "", ()
    op, _, rest = code.partition(" ")
    return op, tuple(x.strip() for x in rest.split(",") if x.strip())


# ------------------------------------------------------------------ what instructions read and write
#: the status register (one resource: an instruction that writes any flag writes "SREG")
SREG = "SREG"
#: read at the return: avr-gcc's zero register r1, and the result (r24:25 for 16 bits)
ZERO_REGISTER = "r1"
RESULT_16 = ("r24", "r25")
_ALU2 = {"add", "sub", "and", "or", "eor"}             # d = d op s; flags
_ALU2_CARRY = {"adc", "sbc"}                           # d = d op s op C; flags
_ALU1 = {"lsl", "lsr", "asr", "neg", "com", "inc", "dec", "swap"}   # d = op d (swap: no flags)
_ALU1_CARRY = {"rol", "ror"}
_IMM = {"subi", "andi", "ori"}
_PRODUCTS = {"mul", "muls", "mulsu"}
#: skip the next instruction (one word here) if a register's bit is clear / set
SKIPS = {"sbrc", "sbrs"}
#: never removed: memory, I/O, the stack and control flow
_EFFECTS = {"st", "std", "push", "pop", "out", "ret", "rjmp", "call", "rcall"}


def _pair(reg: str) -> set[str]:
    n = int(reg[1:])
    return {f"r{n}", f"r{n + 1}"}


def _pointer(arg: str) -> tuple[set[str], bool]:
    """Registers of an X / Y / Z operand (X+, -Y, Z+k ...) and whether it moves them."""
    regs = {"X": {"r26", "r27"}, "Y": {"r28", "r29"}, "Z": {"r30", "r31"}}[arg.strip("-+0123456789")]
    return regs, arg.endswith("+") or arg.startswith("-")


def effects(op: str, args: list[str]) -> tuple[frozenset[str], frozenset[str]] | None:
    """(reads, writes) of an instruction this back end emits, flags as SREG; None if unknown."""
    return _frozen_effects(op, tuple(args))


@lru_cache(maxsize=4096)
def _frozen_effects(op: str, args: tuple[str, ...]) -> tuple[frozenset[str], frozenset[str]] | None:
    known = _effects(op, args)   # the emitter's variants repeat most lines: cached
    return None if known is None else (frozenset(known[0]), frozenset(known[1]))


def _effects(op: str, args: tuple[str, ...]) -> tuple[set[str], set[str]] | None:
    r = [a for a in args if a.startswith("r") and a[1:].isdigit()]
    if op == "mov":
        return {args[1]}, {args[0]}
    if op == "movw":
        return _pair(args[1]), _pair(args[0])
    if op == "ldi":
        return set(), {args[0]}
    if op == "clr":
        return set(), {args[0], SREG}
    if op in _ALU2:
        return set(r), {args[0], SREG}
    if op in _ALU2_CARRY:
        return set(r) | {SREG}, {args[0], SREG}
    if op in _ALU1:
        return {args[0]}, {args[0]} | (set() if op == "swap" else {SREG})
    if op in _ALU1_CARRY:
        return {args[0], SREG}, {args[0], SREG}
    if op in _IMM:
        return {args[0]}, {args[0], SREG}
    if op == "sbci":
        return {args[0], SREG}, {args[0], SREG}
    if op in ("cp", "cpc"):
        return set(r) | ({SREG} if op == "cpc" else set()), {SREG}
    if op in ("cpi", "tst"):
        return {args[0]}, {SREG}
    if op in _PRODUCTS:
        return set(r), {"r0", "r1", SREG}
    if op in ("adiw", "sbiw"):
        return _pair(args[0]), _pair(args[0]) | {SREG}
    if op == "lpm" and not args:
        return {"r30", "r31"}, {"r0"}
    if op in ("ld", "ldd", "lpm"):
        ptr, moves = _pointer(args[1])
        return ptr, {args[0]} | (ptr if moves else set())
    if op in ("st", "std"):
        ptr, moves = _pointer(args[0])
        return ptr | {args[1]}, ptr if moves else set()
    if op in ("push", "out"):
        return {args[-1]}, set()
    if op == "pop":
        return set(), {args[0]}
    if op in SKIPS:   # the next instruction runs or not: `drop_dead`, `path_cycles`
        return {args[0]}, set()
    if op.startswith("br"):
        return {SREG}, set()
    if op == "rjmp":
        return set(), set()
    return None


def peephole(lines: list[str]) -> list[str]:
    """Drop a `clr r26` that finds r26 still zero from the last product, and a `clr r1` whose r1
    is next written by a product before anything reads it (straight-line code only)."""
    out: list[str] = []
    r26_zero = False
    for line in lines:
        op, args = _operands(line)
        if not op:
            if line.strip().endswith(":") or line.strip().startswith("."):
                r26_zero = False
            out.append(line)
            continue
        if op == "clr" and args == ["r26"] and r26_zero:
            continue
        if op.startswith("br") or op in ("rjmp", "ret"):
            r26_zero = False
        elif "r26" in (effects(op, args) or (set(), {"r26"}))[1]:   # unknown: may write it
            r26_zero = op == "clr" and args == ["r26"]
        out.append(line)
    kept: list[str] = []
    for k, line in enumerate(out):
        op, args = _operands(line)
        if op == "clr" and args == ["r1"]:
            for later in out[k + 1:]:
                lop, largs = _operands(later)
                if not lop:
                    if later.strip().endswith(":") or later.strip().startswith("."):
                        break
                    continue
                reads_r1 = "r1" in largs or (lop == "movw" and largs[1:] == ["r0"])   # movw reads r1:r0
                if lop.startswith("br") or lop in ("rjmp", "ret") or reads_r1:
                    break
                if lop in ("mul", "muls", "mulsu"):
                    line = None
                    break
        if line is not None:
            kept.append(line)
    return kept


# ------------------------------------------------------------------ dead instructions
@lru_cache(maxsize=4096)
def _local_label(line: str) -> str | None:
    """The number of a local label line ("3:"), else None."""
    text = line.split(";")[0].strip()
    return text[:-1] if text.endswith(":") and text[:-1].isdigit() else None


def _forward_targets(lines: list[str]):
    """(line index -> local label number, target(k, ref): the line of the label that the
    branch or jump at line k, to `ref` ("3f"), lands on). Raises ValueError for any other ref."""
    labels = {k: name for k, name in enumerate(map(_local_label, lines)) if name}

    def target(k: int, ref: str) -> int:
        name = ref[:-1]
        found = next((j for j in range(k + 1, len(lines)) if labels.get(j) == name), None)
        if not ref.endswith("f") or found is None:
            raise ValueError(f"{lines[k].strip()!r} does not branch forward to a local label")
        return found

    return labels, target


def drop_dead(lines: list[str], result: tuple[str, ...] = RESULT_16) -> list[str]:
    """Remove instructions whose every result (registers and flags) is overwritten or never
    read on any path to the return, e.g. the sign byte of a value whose shift did not need
    it; a SUB / SBC whose difference is never read becomes the CP / CPC of its flags. One
    backward pass (`_liveness`). Memory, I/O, stack and control flow stay; an instruction this
    table does not know stays and is taken to read everything.
    result: the registers of the returned value (read at `ret`, with r1)."""
    keep, compares, _ = _liveness(lines, result, remove=True)
    return [compares.get(k, line) for k, (line, kept) in enumerate(zip(lines, keep)) if kept]


def live_after(lines: list[str], result: tuple[str, ...] = RESULT_16) -> list[set[str]]:
    """What some path reads after each line before writing it (registers and SREG)."""
    return _liveness(lines, result, remove=False)[2]


def _liveness(lines: list[str], result: tuple[str, ...], remove: bool):
    """The backward liveness pass: the step's branches all go forward (`Nf` to the next `N:`),
    so what is live after an instruction is known when it is reached. remove: drop what no
    path reads, and turn a subtraction only its flags are read of into a compare, as it goes.
    Returns (kept per line, line -> its compare, live after each line)."""
    parsed = [_parsed(line) for line in lines]
    labels, target = _forward_targets(lines)
    everything = {f"r{n}" for n in range(32)} | {SREG}
    live_at: dict[int, set[str]] = {}
    at_return = {ZERO_REGISTER, *result}
    live: set[str] = set(at_return)
    keep = [True] * len(lines)
    compares: dict[int, str] = {}   # line -> the compare that replaces a subtraction
    after_line: list[set[str]] = [set()] * len(lines)
    for k in range(len(lines) - 1, -1, -1):
        op, args = parsed[k]
        if not remove:
            after_line[k] = set(live)
        if k in labels:
            live_at[k] = set(live)
        if not op:
            continue
        if op == "rjmp":
            live = set(live_at[target(k, args[0])])
            continue
        if op == "ret":
            live = set(at_return)
            continue
        after = set(live)
        if op.startswith("br"):
            after |= live_at[target(k, args[-1])]
            if not remove:
                after_line[k] = after
        known = _frozen_effects(op, args)
        if known is None:
            live = after | everything
            continue
        reads, writes = known
        if k > 0 and parsed[k - 1][0] in SKIPS:   # may not run: kept, and what it writes may stay live
            live = after | reads
            continue
        if remove and op not in _EFFECTS and not op.startswith("br") and writes and not writes & after:
            keep[k] = False
            live = after
            continue
        if remove and op in _COMPARE_OF and args[0] not in after:   # only the flags are read: compare
            compares[k] = f"{_COMPARE_OF[op]} {', '.join(args)}"
            writes = {SREG}
        live = (after - writes) | reads
    return keep, compares, after_line


def add_to_cleared(lines: list[str], result: tuple[str, ...] = RESULT_16) -> list[str]:
    """`clr rA` then `add rA, rB` is `mov rA, rB`, with the carry clear (0 + rB never carries):
    so the next `adc` becomes `add`; where no ADC follows, only if no path reads the flags the
    ADD set. (A work copy's byte below a shifted operand starts as zero.)"""
    live: list[set[str]] | None = None   # computed only if a lone ADD needs it
    out, k = [], 0
    while k < len(lines):
        op, args = _parsed(lines[k])
        nop, nargs = _parsed(lines[k + 1]) if k + 1 < len(lines) else ("", ())
        if op == "clr" and nop == "add" and nargs[0] == args[0] and nargs[1] != args[0]:
            after = _parsed(lines[k + 2]) if k + 2 < len(lines) else ("", ())
            if after[0] == "adc":
                out += [f"mov {args[0]}, {nargs[1]}", f"add {', '.join(after[1])}"]
                k += 3
                continue
            live = live or live_after(lines, result)
            if SREG not in live[k + 1]:
                out.append(f"mov {args[0]}, {nargs[1]}")
                k += 2
                continue
        out.append(lines[k])
        k += 1
    return out


#: instructions that take any register r2-r31 where they take one (not those with an immediate,
#: nor MULS / MULSU, nor the pair instructions), and those that take r16-r31 only
_ANY_REGISTER = _ALU2 | _ALU2_CARRY | _ALU1 | _ALU1_CARRY | {"mov", "clr", "cp", "cpc", "tst", "ldd", "ld", "std",
                                                             "st", "mul", "push", "pop"}
_HIGH_REGISTER = _IMM | {"ldi", "sbci", "cpi"}


def forward_copies(lines: list[str], result: tuple[str, ...] = RESULT_16) -> list[str]:
    """`mov rC, rA` where rA dies: if rA was computed just before from a fresh definition (a
    straight run that neither reads nor writes rC), compute it in rC instead and drop the MOV;
    e.g. a sign byte made in one register and copied into a work copy's. Repeated until none
    is left."""
    while True:
        live = live_after(lines, result)
        for k, line in enumerate(lines):
            op, args = _operands(line)
            if op != "mov" or args[1] in live[k] or {args[0], args[1]} & {"r0", "r1"}:
                continue
            start = _fresh_run(lines, k, args[0], args[1])
            if start is not None:
                lines = lines[:start] + [_renamed(x, args[1], args[0]) for x in lines[start:k]] + lines[k + 1:]
                break
        else:
            return lines


def _fresh_run(lines: list[str], k: int, dst: str, src: str) -> int | None:
    """The first line of the straight run before line k that computes src afresh (its first
    instruction writes src without reading it) and never touches dst; None if there is none
    or src cannot live in dst there."""
    high = int(dst[1:]) >= 16
    for j in range(k - 1, -1, -1):
        op, args = _operands(lines[j])
        if not op:
            if lines[j].split(";")[0].strip():   # a label or directive: the run would not be straight
                return None
            continue
        known = effects(op, args)
        if known is None or op.startswith("br") or op in SKIPS or op in ("rjmp", "ret"):
            return None
        if j > 0 and _operands(lines[j - 1])[0] in SKIPS:
            return None
        reads, writes = known
        if dst in reads | writes or (src in reads | writes and src not in args):   # (a pointer's half)
            return None
        if src in reads | writes and op not in _ANY_REGISTER and not (high and op in _HIGH_REGISTER):
            return None
        if src in writes and src not in reads:
            return j
    return None


def _renamed(line: str, old: str, new: str) -> str:
    """The line with register operand old replaced by new (its comment kept)."""
    op, args = _operands(line)
    if old not in args:
        return line
    comment = line.partition(";")[2]
    code = f"{op} {', '.join(new if a == old else a for a in args)}"
    return f"{code:<24}; {comment.strip()}" if comment.strip() else code


#: a subtraction whose difference no path reads is the compare that sets the same flags
_COMPARE_OF = {"sub": "cp", "sbc": "cpc"}


def compare_with_zero(lines: list[str], zero: str = "r26") -> list[str]:
    """`clr rA` then `cp rA, rB` compares rB with zero: read `zero` instead (a register nothing
    but one clear at the entry writes), so that the clear goes if nothing else reads rA
    (drop_dead after this). Unchanged if `zero` is written anywhere else."""
    def writes(line: str) -> bool:
        op, args = _operands(line)
        known = effects(op, args) if op and op != "ret" else (set(), set())
        return known is None or zero in known[1]   # an instruction this table does not know may

    writers = [k for k, line in enumerate(lines) if writes(line)]
    if len(writers) != 1 or _operands(lines[writers[0]]) != ("clr", [zero]):
        return lines
    out = list(lines)
    for k in range(writers[0] + 1, len(lines) - 1):
        op, args = _operands(lines[k])
        nop, nargs = _operands(lines[k + 1])
        if op == "clr" and nop == "cp" and nargs[0] == args[0]:
            out[k + 1] = f"cp {zero}, {nargs[1]}"
    return out


def zero_once(lines: list[str], reg: str = "r26") -> list[str]:
    """One `clr reg` first instead of every one in lines, if nothing else writes reg and no
    instruction reads the flags a removed clear set (the next to touch them writes them)."""
    clears = [k for k, line in enumerate(lines) if _operands(line) == ("clr", [reg])]
    for k, line in enumerate(lines):
        op, args = _operands(line)
        e = effects(op, args) if op else None
        if op and (e is None or reg in e[1]) and k not in clears:
            return lines
    for k in clears:
        for later in lines[k + 1:]:
            op, args = _operands(later)
            if not op:
                if later.strip().endswith(":") or later.strip().startswith("."):
                    return lines
                continue
            reads, writes = effects(op, args) or ({SREG}, set())
            if SREG in reads:
                return lines
            if SREG in writes:
                break
    if not clears:
        return lines
    return [f"clr {reg}"] + [line for k, line in enumerate(lines) if k not in clears]


#: cycles of the ATmega328P's multi-cycle instructions this back end emits (the rest take 1;
#: a branch 1 when not taken)
_CYCLES = {"ld": 2, "ldd": 2, "st": 2, "std": 2, "mul": 2, "muls": 2, "mulsu": 2, "adiw": 2, "sbiw": 2,
           "push": 2, "pop": 2, "rjmp": 2, "lpm": 3, "ret": 4}


def static_cycles(lines: list[str]) -> int:
    """Every instruction's cycles once, branches not taken: not a path's time, but variants of
    one step differ in straight-line code (moves, loads, pushes), which this ranks."""
    return sum(_CYCLES.get(op, 1) for op, _ in map(_operands, lines) if op)


def path_cycles(lines: list[str], never: str | None = None) -> tuple[int, int]:
    """(shortest, longest) cycles of a path from the first line to the end: a branch takes 2
    cycles taken and 1 not, RJMP 2; a branch whose comment contains `never` is taken as not
    taken. The step's branches all go forward (`Nf`), so one backward pass gives both."""
    parsed = [_operands(line) for line in lines]
    _, target = _forward_targets(lines)
    short, long_ = [0] * (len(lines) + 1), [0] * (len(lines) + 1)
    for k in range(len(lines) - 1, -1, -1):
        op, args = parsed[k]
        if not op:
            short[k], long_[k] = short[k + 1], long_[k + 1]
        elif op == "rjmp":
            t = target(k, args[0])
            short[k], long_[k] = 2 + short[t], 2 + long_[t]
        elif op in SKIPS:   # the skipped instruction is one word: 2 cycles when skipped
            short[k], long_[k] = min(1 + short[k + 1], 2 + short[k + 2]), max(1 + long_[k + 1], 2 + long_[k + 2])
        elif op.startswith("br") and not (never and never in lines[k]):
            t = target(k, args[-1])
            short[k], long_[k] = min(1 + short[k + 1], 2 + short[t]), max(1 + long_[k + 1], 2 + long_[t])
        else:
            c = _CYCLES.get(op, 1)
            short[k], long_[k] = c + short[k + 1], c + long_[k + 1]
    return short[0], long_[0]
