"""Peephole clean-up of the fixed step's AVR assembly (codegen.fixed.avr_asm).

The node-by-node lowering clears r26 (the zero a product sequence uses) and r1 (avr-gcc's zero
register, which MUL overwrites) after every product, since it cannot see what follows. Two
passes over the straight-line text remove the clears nothing needs; a label, branch or return
ends what a pass assumes. Interrupt handlers do not rely on r1 on entry (avr-gcc's ISR
prologue clears it), and the step returns with r1 cleared.
"""

from __future__ import annotations


def _operands(line: str) -> tuple[str, list[str]]:
    code = line.split(";")[0].strip()
    if not code or code.endswith(":") or code.startswith("."):
        return "", []
    op, _, rest = code.partition(" ")
    return op, [x.strip() for x in rest.split(",") if x.strip()]


def _writes(op: str, args: list[str]) -> set[str]:
    """Registers an instruction of this back end writes (X+ moves r26:27; products r0:1)."""
    out = set()
    if op in ("mul", "muls", "mulsu"):
        out |= {"r0", "r1"}
    if op in ("st", "ld") and any(a.startswith("X") for a in args):
        out |= {"r26", "r27"}
    if op in ("movw", "adiw", "sbiw") and args:
        n = int(args[0][1:])
        out |= {f"r{n}", f"r{n + 1}"}
    elif args and op not in ("st", "std", "cp", "cpc", "cpi", "out", "push") and args[0].startswith("r"):
        out.add(args[0])
    return out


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
        elif "r26" in _writes(op, args):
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
