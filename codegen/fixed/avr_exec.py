"""A host-side executor of the AVR subset the fixed step uses (codegen.fixed.avr_ir.OPCODES).

`Machine(n)` is n ATmega328P cores side by side: 32 registers, the status register (C Z N V S
H T I), 2 KiB of SRAM in the data space (0x0100-0x08FF, with the I/O space below it), the stack
and a flash holding the step's tables. `Machine.call(program, name)` runs a function on all n
at once, as a CALL does (the return address on the stack, CALL's 4 cycles), until its RET; each
machine takes its own path through the branches and skips and counts its own cycles by the
datasheet (taken branch 2, not taken 1, skip over a one-word instruction 2). `run_step` places a
step's inputs where its layout says (q at Y, d at Z), runs it, and reads its outputs back: every
emitted variant is checked against codegen.fixed.int_model this way on any machine, in well
under a second for thousands of cases; simavr stays the final check on the real chip's model.

Semantics follow the AVR Instruction Set Manual (Microchip DS40002198) opcode by opcode, flags
as its tables define them (e.g. SBC: Z is cleared by a non-zero result and otherwise kept;
MULSU: C is bit 15 of the product); `OPCODES` is the subset, and an instruction outside it is
refused when the items are built. Program addresses are item positions, not flash words:
nothing in the step reads its own code (LPM reads the tables' flash, `symbols`).

Written by hand because no maintained Python AVR simulator fits: pysimavr (2016) wraps simavr
itself, avrsim (MyHDL, 2016) and avrzero (0.0.3, 2022) are unmaintained, simavr and yasimavr run
machine code (so avr-gcc and binutils would be needed to assemble each variant first, the
dependency this module removes), and unicorn has no AVR. None runs thousands of inputs at once,
which numpy over the cases does here: the machines that stand at the same instruction run it
together, the lowest first (with the step's forward branches each instruction runs once).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from kappa.codegen.fixed.avr_ir import SREG_IO, Directive, Ins, Item, Label, Ptr, Sym

C, Z, N, V, S, H, T, I = range(8)   # SREG bits
SREG_NAMES = "CZNVSHTI"
DATA_SIZE = 0x900   # registers and I/O (0x00-0xFF), SRAM 0x0100-0x08FF
SRAM_START, RAMEND = 0x100, 0x8FF
IO_OFFSET = 0x20   # I/O address A is data address A + 0x20
_RETURN = -1       # the return address the harness pushes (`call`)


class ExecError(RuntimeError):
    """The code did what the executor does not model (or what would be a bug on the chip):
    a memory access outside SRAM, an unknown symbol, a runaway program."""


@dataclass
class Program:
    """Items resolved for execution: the instructions, each branch's target index, entries."""

    code: list[Ins]
    targets: list[int]      # instruction index a branch / jump goes to (-1 elsewhere)
    entries: dict[str, int]  # function name -> index of its first instruction

    @classmethod
    def of(cls, items: Sequence[Item]) -> "Program":
        code: list[Ins] = []
        labels: list[tuple[int, int]] = []   # (label number, index of the next instruction)
        entries: dict[str, int] = {}
        for item in items:
            if isinstance(item, Ins):
                code.append(item)
            elif isinstance(item, Label):
                labels.append((item.n, len(code)))
            elif isinstance(item, Directive) and item.text.endswith(":") and not item.text.startswith("."):
                entries[item.text[:-1]] = len(code)
        targets = [-1] * len(code)
        for k, ins in enumerate(code):
            if ins.kind in ("branch", "jump"):
                found = [at for n, at in labels if n == ins.target and at > k]
                if not found:
                    raise ExecError(f"{ins!r} at {k}: no label {ins.target} after it")
                targets[k] = min(found)
        return cls(code, targets, entries)


def _u(x) -> np.ndarray:
    return np.asarray(x, dtype=np.int32)


class Machine:
    """n AVR cores: r (32, n) registers, sreg (8, n) flags, data (DATA_SIZE, n) bytes, sp (n,),
    a shared flash image (`load_flash`) and the cycles each has run."""

    def __init__(self, n: int = 1) -> None:
        self.n = n
        self.r = np.zeros((32, n), dtype=np.uint8)
        self.sreg = np.zeros((8, n), dtype=bool)
        self.data = np.zeros((DATA_SIZE, n), dtype=np.uint8)
        self.sp = np.full(n, RAMEND, dtype=np.int32)
        self.flash = np.zeros(0x8000, dtype=np.uint8)
        self.symbols: dict[str, int] = {}
        self.cycles = np.zeros(n, dtype=np.int64)
        self.io_writes: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []  # (I/O address, cases, values, cycle)
        self.written = np.zeros(DATA_SIZE, dtype=bool)  # data bytes some store wrote
        self._code: list[Ins] = []   # the program being run (a skip looks at the next instruction)

    # ------------------------------------------------------------ set-up
    def load_flash(self, name: str, address: int, data: bytes) -> None:
        """Put data at a flash byte address and name it (LDI lo8(name) / hi8(name))."""
        self.flash[address:address + len(data)] = np.frombuffer(data, dtype=np.uint8)
        self.symbols[name] = address

    def set_bytes(self, address: int, values, nbytes: int) -> None:
        """Store integers (one per machine, or one for all) little-endian at a data address."""
        v = np.broadcast_to(np.asarray(values, dtype=np.int64), (self.n,))
        for k in range(nbytes):
            self.data[address + k] = (v >> (8 * k)) & 0xFF

    def get_bytes(self, address: int, nbytes: int, signed: bool = True) -> np.ndarray:
        """The integers (one per machine) at a data address, little-endian."""
        v = np.zeros(self.n, dtype=np.int64)
        for k in range(nbytes):
            v |= self.data[address + k].astype(np.int64) << (8 * k)
        if signed:
            v = np.where(v >= 1 << (8 * nbytes - 1), v - (1 << (8 * nbytes)), v)
        return v

    def set_pair(self, r: int, values) -> None:
        v = np.broadcast_to(np.asarray(values, dtype=np.int64), (self.n,))
        self.r[r], self.r[r + 1] = v & 0xFF, (v >> 8) & 0xFF

    def registers(self, regs: Sequence[int], signed: bool = True) -> np.ndarray:
        """The integer in registers regs (least significant first), per machine."""
        v = np.zeros(self.n, dtype=np.int64)
        for k, r in enumerate(regs):
            v |= self.r[r].astype(np.int64) << (8 * k)
        if signed:
            v = np.where(v >= 1 << (8 * len(regs) - 1), v - (1 << (8 * len(regs))), v)
        return v

    # ------------------------------------------------------------ running
    def call(self, program: Program | Sequence[Item], name: str, call_cycles: int = 4,
             max_steps: int = 1_000_000) -> np.ndarray:
        """Run function `name` as a CALL does: push a return address, run until the RET that
        pops it. Returns the cycles each machine took, CALL (call_cycles) and RET included."""
        if not isinstance(program, Program):
            program = Program.of(program)
        if name not in program.entries:
            raise ExecError(f"no function {name!r} in the program")
        start = self.cycles.copy()
        everyone = np.arange(self.n)
        self._push(everyone, np.full(self.n, _RETURN), 2)
        self.cycles += call_cycles
        pc = np.full(self.n, program.entries[name], dtype=np.int64)
        running = np.ones(self.n, dtype=bool)
        steps = 0
        code, targets = program.code, program.targets
        self._code = code
        while running.any():
            k = int(pc[running].min())
            if k >= len(code):
                raise ExecError(f"ran past the end of the code (after {code[-1]!r})")
            m = np.flatnonzero(running & (pc == k))
            ins = code[k]
            nxt = _HANDLERS[ins.op](self, ins, m, k, targets[k])
            if nxt is None:   # straight on
                pc[m] = k + 1
                self.cycles[m] += ins.cycles
            elif isinstance(nxt, tuple):   # (where, cycles) per machine of m
                where, cycles = nxt
                pc[m] = where
                self.cycles[m] += cycles
            stop = pc[m] == _RETURN
            if stop.any():
                running[m[stop]] = False
            steps += 1
            if steps > max_steps:
                raise ExecError(f"more than {max_steps} steps: a loop that does not end?")
        return self.cycles - start

    # ------------------------------------------------------------ helpers of the handlers
    def _pointer(self, ptr: Ptr, m: np.ndarray) -> np.ndarray:
        lo, hi = ptr.regs
        return self.r[lo, m].astype(np.int64) | (self.r[hi, m].astype(np.int64) << 8)

    def _advance(self, ptr: Ptr, m: np.ndarray, value: np.ndarray) -> None:
        lo, hi = ptr.regs
        v = (value + 1) & 0xFFFF
        self.r[lo, m], self.r[hi, m] = v & 0xFF, v >> 8

    def _check_sram(self, address: np.ndarray, what: str) -> None:
        if address.size and (address.min() < SRAM_START or address.max() > RAMEND):
            bad = int(address[(address < SRAM_START) | (address > RAMEND)][0])
            raise ExecError(f"{what} at data address 0x{bad:04x}, outside SRAM 0x{SRAM_START:04x}-0x{RAMEND:04x}")

    def _push(self, m: np.ndarray, values: np.ndarray, nbytes: int) -> None:
        for k in range(nbytes):   # low byte first (a return address ends up high byte first)
            self._check_sram(self.sp[m], "push")
            self.data[self.sp[m], m] = (np.asarray(values) >> (8 * k)) & 0xFF
            self.sp[m] -= 1

    def _pop(self, m: np.ndarray, nbytes: int) -> np.ndarray:
        v = np.zeros(m.size, dtype=np.int64)
        for k in reversed(range(nbytes)):
            self.sp[m] += 1
            self._check_sram(self.sp[m], "pop")
            v |= self.data[self.sp[m], m].astype(np.int64) << (8 * k)
        return v

    def immediate(self, k) -> int:
        if isinstance(k, Sym):
            if k.name not in self.symbols:
                raise ExecError(f"unknown symbol {k.name!r}")
            address = self.symbols[k.name]
            return address & 0xFF if k.part == "lo8" else (address >> 8) & 0xFF
        return int(k) & 0xFF


# ------------------------------------------------------------------ flags (AVR Instruction Set Manual)
def _bit(x: np.ndarray, b: int) -> np.ndarray:
    return ((x >> b) & 1).astype(bool)


def _add_flags(M: Machine, m, d, r, R) -> None:
    """ADD / ADC (and LSL, ROL: d + d): H, V, N, Z, C, S of R = d + r (+ C)."""
    d3, r3, R3, d7, r7, R7 = _bit(d, 3), _bit(r, 3), _bit(R, 3), _bit(d, 7), _bit(r, 7), _bit(R, 7)
    M.sreg[H, m] = (d3 & r3) | (r3 & ~R3) | (~R3 & d3)
    M.sreg[V, m] = (d7 & r7 & ~R7) | (~d7 & ~r7 & R7)
    M.sreg[N, m] = R7
    M.sreg[Z, m] = R == 0
    M.sreg[C, m] = (d7 & r7) | (r7 & ~R7) | (~R7 & d7)
    M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]


def _sub_flags(M: Machine, m, d, r, R, keep_z: bool) -> None:
    """SUB, SUBI, CP, CPI (keep_z False) and SBC, SBCI, CPC (keep_z: Z stays set only if the
    result is 0 and Z was set): H, V, N, Z, C, S of R = d - r (- C)."""
    d3, r3, R3, d7, r7, R7 = _bit(d, 3), _bit(r, 3), _bit(R, 3), _bit(d, 7), _bit(r, 7), _bit(R, 7)
    M.sreg[H, m] = (~d3 & r3) | (r3 & R3) | (R3 & ~d3)
    M.sreg[V, m] = (d7 & ~r7 & ~R7) | (~d7 & r7 & R7)
    M.sreg[N, m] = R7
    M.sreg[Z, m] = (R == 0) & M.sreg[Z, m] if keep_z else R == 0
    M.sreg[C, m] = (~d7 & r7) | (r7 & R7) | (R7 & ~d7)
    M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]


def _logic_flags(M: Machine, m, R) -> None:
    """AND, OR, EOR (CLR, TST), ANDI, ORI: V = 0, N, Z, S = N; C and H unchanged."""
    M.sreg[V, m] = False
    M.sreg[N, m] = _bit(R, 7)
    M.sreg[Z, m] = R == 0
    M.sreg[S, m] = M.sreg[N, m]


def _shift_flags(M: Machine, m, R, carry) -> None:
    """LSR, ROR, ASR (and LSL, ROL besides H): C = the bit shifted out, N, V = N xor C,
    S = N xor V, Z."""
    M.sreg[C, m] = carry
    M.sreg[N, m] = _bit(R, 7)
    M.sreg[V, m] = M.sreg[N, m] ^ M.sreg[C, m]
    M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]
    M.sreg[Z, m] = R == 0


# ------------------------------------------------------------------ the opcodes
def _reg(M, r, m) -> np.ndarray:
    return M.r[r, m].astype(np.int32)


def _add(M, ins, m, k, t):
    d, s = ins.args
    a, b = _reg(M, d, m), _reg(M, s, m)
    c = M.sreg[C, m].astype(np.int32) if ins.op == "adc" else 0
    R = (a + b + c) & 0xFF
    _add_flags(M, m, a, b, R)
    M.r[d, m] = R


def _sub(M, ins, m, k, t):
    d, s = ins.args
    a = _reg(M, d, m)
    b = _reg(M, s, m) if ins.op in ("sub", "sbc", "cp", "cpc") else np.full(m.size, M.immediate(s), np.int32)
    carry = ins.op in ("sbc", "sbci", "cpc")
    c = M.sreg[C, m].astype(np.int32) if carry else 0
    R = (a - b - c) & 0xFF
    _sub_flags(M, m, a, b, R, keep_z=carry)
    if ins.op not in ("cp", "cpc", "cpi"):
        M.r[d, m] = R


def _logic(M, ins, m, k, t):
    d, s = ins.args
    a = _reg(M, d, m)
    b = _reg(M, s, m) if ins.op in ("and", "or", "eor") else M.immediate(s)
    R = {"and": a & b, "andi": a & b, "or": a | b, "ori": a | b, "eor": a ^ b}[ins.op]
    _logic_flags(M, m, R)
    M.r[d, m] = R


def _clr(M, ins, m, k, t):   # EOR Rd, Rd
    _logic_flags(M, m, np.zeros(m.size, np.int32))
    M.r[ins.args[0], m] = 0


def _tst(M, ins, m, k, t):   # AND Rd, Rd
    _logic_flags(M, m, _reg(M, ins.args[0], m))


def _one(M, ins, m, k, t):
    d = ins.args[0]
    a = _reg(M, d, m)
    op = ins.op
    if op in ("lsl", "rol"):   # ADD / ADC Rd, Rd
        R = ((a << 1) | (M.sreg[C, m].astype(np.int32) if op == "rol" else 0)) & 0xFF
        _add_flags(M, m, a, a, R)
    elif op in ("lsr", "ror", "asr"):
        top = {"lsr": 0, "ror": M.sreg[C, m].astype(np.int32) << 7, "asr": a & 0x80}[op]
        R = top | (a >> 1)
        _shift_flags(M, m, R, _bit(a, 0))
    elif op == "com":
        R = 0xFF - a
        _logic_flags(M, m, R)
        M.sreg[C, m] = True
    elif op == "neg":
        R = (-a) & 0xFF
        M.sreg[H, m] = _bit(R, 3) | _bit(a, 3)
        M.sreg[V, m] = R == 0x80
        M.sreg[N, m] = _bit(R, 7)
        M.sreg[Z, m] = R == 0
        M.sreg[C, m] = R != 0
        M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]
    elif op in ("inc", "dec"):
        R = (a + (1 if op == "inc" else -1)) & 0xFF
        M.sreg[V, m] = R == (0x80 if op == "inc" else 0x7F)
        M.sreg[N, m] = _bit(R, 7)
        M.sreg[Z, m] = R == 0
        M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]
    else:   # swap: no flags
        R = ((a & 0x0F) << 4) | (a >> 4)
    M.r[d, m] = R


def _word(M, ins, m, k, t):   # ADIW / SBIW Rd+1:Rd, K
    d, K = ins.args
    v = _reg(M, d, m) | (_reg(M, d + 1, m) << 8)
    R = (v + K if ins.op == "adiw" else v - K) & 0xFFFF
    h7, R15 = _bit(v, 15), _bit(R, 15)
    M.sreg[V, m] = (~h7 & R15) if ins.op == "adiw" else (h7 & ~R15)
    M.sreg[N, m] = R15
    M.sreg[Z, m] = R == 0
    M.sreg[C, m] = (~R15 & h7) if ins.op == "adiw" else (R15 & ~h7)
    M.sreg[S, m] = M.sreg[N, m] ^ M.sreg[V, m]
    M.r[d, m], M.r[d + 1, m] = R & 0xFF, R >> 8


def _multiply(M, ins, m, k, t):
    d, s = ins.args
    a, b = _reg(M, d, m), _reg(M, s, m)
    if ins.op in ("muls", "mulsu"):
        a = np.where(a >= 128, a - 256, a)
    if ins.op == "muls":
        b = np.where(b >= 128, b - 256, b)
    R = (a * b) & 0xFFFF
    M.sreg[C, m] = _bit(R, 15)
    M.sreg[Z, m] = R == 0
    M.r[0, m], M.r[1, m] = R & 0xFF, R >> 8


def _mov(M, ins, m, k, t):
    d, s = ins.args
    M.r[d, m] = M.r[s, m]


def _movw(M, ins, m, k, t):
    d, s = ins.args
    M.r[d, m], M.r[d + 1, m] = M.r[s, m], M.r[s + 1, m]


def _ldi(M, ins, m, k, t):
    M.r[ins.args[0], m] = M.immediate(ins.args[1])


def _load(M, ins, m, k, t):
    d, ptr = ins.args
    base = M._pointer(ptr, m)
    address = base + ptr.disp
    if ins.op == "lpm":
        if address.max(initial=0) >= M.flash.size:
            raise ExecError(f"LPM beyond flash at 0x{int(address.max()):04x}")
        M.r[d, m] = M.flash[address]
    else:
        M._check_sram(address, ins.op)
        M.r[d, m] = M.data[address, m]
    if ptr.post:
        M._advance(ptr, m, base)


def _store(M, ins, m, k, t):
    ptr, s = ins.args
    base = M._pointer(ptr, m)
    address = base + ptr.disp
    M._check_sram(address, ins.op)
    M.data[address, m] = M.r[s, m]
    M.written[np.unique(address)] = True
    if ptr.post:
        M._advance(ptr, m, base)


def _push(M, ins, m, k, t):
    M._push(m, M.r[ins.args[0], m].astype(np.int64), 1)


def _pop(M, ins, m, k, t):
    M.r[ins.args[0], m] = M._pop(m, 1)


def _out(M, ins, m, k, t):
    a, s = ins.args
    values = M.r[s, m].copy()
    M.io_writes.append((a, m.copy(), values, M.cycles[m].copy()))
    if a == SREG_IO:
        M.sreg[:, m] = (values[None, :] >> np.arange(8)[:, None]) & 1
    M.data[IO_OFFSET + a, m] = values


def _in(M, ins, m, k, t):
    d, a = ins.args
    if a == SREG_IO:
        M.r[d, m] = (M.sreg[:, m].astype(np.int32) << np.arange(8)[:, None]).sum(axis=0)
    else:
        M.r[d, m] = M.data[IO_OFFSET + a, m]


_CONDITIONS = {"breq": (Z, True), "brne": (Z, False), "brcs": (C, True), "brlo": (C, True), "brcc": (C, False),
               "brsh": (C, False), "brmi": (N, True), "brpl": (N, False), "brlt": (S, True), "brge": (S, False),
               "brvs": (V, True), "brvc": (V, False)}


def _branch(M, ins, m, k, t):
    flag, when = _CONDITIONS[ins.op]
    taken = M.sreg[flag, m] == when
    return np.where(taken, t, k + 1), np.where(taken, 2, 1)


def _rjmp(M, ins, m, k, t):
    return np.full(m.size, t), np.full(m.size, 2)


def _skip(M, ins, m, k, t):
    r, b = ins.args
    bit = _bit(_reg(M, r, m), b)
    skip = ~bit if ins.op == "sbrc" else bit
    # 2 cycles over a one-word instruction, 3 over a two-word one (CALL)
    words = M._code[k + 1].spec.words if k + 1 < len(M._code) else 1
    return np.where(skip, k + 2, k + 1), np.where(skip, 1 + words, 1)


def _ret(M, ins, m, k, t):
    where = M._pop(m, 2)
    where = np.where(where == (_RETURN & 0xFFFF), _RETURN, where)
    return where, np.full(m.size, ins.cycles)


def _call(M, ins, m, k, t):
    raise ExecError(f"{ins!r}: calls inside the step are not modelled (the step makes none)")


_HANDLERS = {
    **dict.fromkeys(("add", "adc"), _add),
    **dict.fromkeys(("sub", "sbc", "cp", "cpc", "subi", "sbci", "cpi"), _sub),
    **dict.fromkeys(("and", "or", "eor", "andi", "ori"), _logic),
    "clr": _clr, "tst": _tst,
    **dict.fromkeys(("lsl", "rol", "lsr", "ror", "asr", "com", "neg", "inc", "dec", "swap"), _one),
    **dict.fromkeys(("adiw", "sbiw"), _word),
    **dict.fromkeys(("mul", "muls", "mulsu"), _multiply),
    "mov": _mov, "movw": _movw, "ldi": _ldi,
    **dict.fromkeys(("ldd", "ld", "lpm"), _load),
    **dict.fromkeys(("std", "st"), _store),
    "push": _push, "pop": _pop, "out": _out, "in": _in,
    **dict.fromkeys(_CONDITIONS, _branch),
    "rjmp": _rjmp, "sbrc": _skip, "sbrs": _skip, "ret": _ret, "call": _call, "rcall": _call,
}


# ------------------------------------------------------------------ a step
#: where run_step puts q (kappa_q_t) and d (kappa_derived_t) in SRAM, and the tables in flash
Q_ADDRESS, D_ADDRESS, TABLE_ADDRESS = 0x0100, 0x0200, 0x1F3   # (a table straddles 256-byte pages)


@dataclass
class StepRun:
    """What `run_step` measured: outputs (port -> integers), the returned value, the cycles of
    each case from the function's entry to its RET (included; the CALL not: as
    codegen.fixed.avr_peephole.path_cycles counts), and the machine after the call."""

    outputs: dict[tuple[int, int], np.ndarray]
    returned: np.ndarray
    cycles: np.ndarray
    machine: Machine
    registers_at_call: np.ndarray   # (32, n): what the registers held when the step was called


def run_step(step, layout, inputs: Mapping[tuple[int, int], np.ndarray], n: int | None = None,
             garbage_seed: int | None = 1) -> StepRun:
    """Run an AsmStep (codegen.fixed.avr_step) on n cases: inputs (port -> integer per case, or
    one for all, as codegen.fixed.int_model.run takes them) at their fields (layout: q's parts
    from Y, d from Z), the tables the step reads in flash; outputs read from their fields.
    garbage_seed: the registers the step may not rely on, and the output fields, start as
    random bytes (None: zeros), so that a read of something never written shows."""
    if n is None:
        n = max([np.size(v) for v in inputs.values()] + [1])
    M = Machine(n)
    at = TABLE_ADDRESS
    for name, values in step.tables:
        M.load_flash(name, at, np.asarray(values, dtype="<i2").tobytes())
        at += 2 * len(values) + 1
    if garbage_seed is not None:
        rng = np.random.default_rng(garbage_seed)
        M.r[:] = rng.integers(0, 256, M.r.shape, dtype=np.uint8)
        M.sreg[:] = rng.integers(0, 2, M.sreg.shape).astype(bool)
        for base, offset, nbytes in layout.outputs.values():
            address = (D_ADDRESS if base == "d" else Q_ADDRESS) + offset
            M.data[address:address + nbytes] = rng.integers(0, 256, (nbytes, n), dtype=np.uint8)
    M.r[1] = 0   # avr-gcc's zero register, as the ABI promises at a call
    for port, (base, offset, nbytes) in layout.inputs.items():
        if port in inputs:
            M.set_bytes((D_ADDRESS if base == "d" else Q_ADDRESS) + offset, inputs[port], nbytes)
    M.set_pair(24, Q_ADDRESS)
    M.set_pair(22, D_ADDRESS)
    M.written[:] = False
    at_call = M.r.copy()
    cycles = M.call(step.items, step.name, call_cycles=0)
    outputs = {port: M.get_bytes((D_ADDRESS if base == "d" else Q_ADDRESS) + offset, nbytes)
               for port, (base, offset, nbytes) in layout.outputs.items()}
    return StepRun(outputs, M.registers(step.result), cycles, M, at_call)


__all__ = ["ExecError", "Machine", "Program", "StepRun", "run_step", "SREG_NAMES", "C", "Z", "N", "V", "S", "H"]
