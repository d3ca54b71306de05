"""The host-side executor (codegen.fixed.avr_exec) against simavr, the emulated ATmega328P.

1. Straight-line code: one function runs every opcode of the subset on operands worked for
   the flags' corner cases and on random ones, writing each result and SREG to GPIOR1, with
   branches both ways, skips both ways, RJMP, loads, stores, the stack and LPM between. simavr
   logs every GPIOR1 write with its cycle: the executor must give the same bytes at the same
   cycles (counted from the call).
2. Every emitted variant of the lever arm's and the damped pendulum's steps (default and
   model-assisted law) is linked into test firmware (as many as fit the 32 KiB flash per ELF)
   and run in simavr on the bench's recorded samples (host.bench_avr.recorded_inputs, in
   sequence), the box corners and random cases of the bench's parameter sets (kappa_w < 1:
   the product path): every byte of q and the returned value must equal the executor's, and
   each call's cycles (marker to marker) must be the executor's count of the function plus one
   constant, the call's own overhead, for every variant, case and path.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from kappa.codegen import paths
from kappa.codegen.controller import ControllerOptions
from kappa.codegen.fixed import avr_asm
from kappa.codegen.fixed.avr_exec import Machine, run_step
from kappa.codegen.fixed.avr_ir import Ins, parse
from kappa.codegen.fixed.backend import cached_build, derived_formats, state_aliases, step_layout
from kappa.codegen.specs import load_spec
from kappa.host import emulator
from support.avr_cases import bench_cases

pytestmark = [pytest.mark.avr, pytest.mark.slow]

BUILD = paths.build_dir("avr_exec_vs_simavr")
FLASH_BYTES = 32768
CFLAGS = ["-mmcu=atmega328p", "-Os", "-std=gnu99", "-Wall", "-Werror"]


def build_elf(name: str, source: str) -> Path:
    """avr-gcc the source into BUILD/name.elf (rebuilt when the source changes)."""
    BUILD.mkdir(parents=True, exist_ok=True)
    c, elf = BUILD / f"{name}.c", BUILD / f"{name}.elf"
    if not (elf.exists() and c.exists() and c.read_text() == source):
        c.write_text(source)
        proc = subprocess.run(["avr-gcc", *CFLAGS, str(c), "-o", str(elf)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-3000:]
    return elf


def asm_block(lines) -> str:
    """A top-level __asm__ statement of lines (quotes escaped)."""
    quoted = (line.replace('"', '\\"') for line in lines)
    return "__asm__ (\n" + "".join(f'    "    {line}\\n"\n' for line in quoted) + ");\n"


def c_bytes(rows) -> str:
    return ",\n".join("    {" + ", ".join(str(int(v)) for v in row) + "}" for row in rows)


# ------------------------------------------------------------------ 1. straight-line code
_RR = ("add", "adc", "sub", "sbc", "and", "or", "eor", "cp", "cpc", "mul", "muls", "mulsu")
_IMM = ("subi", "sbci", "cpi", "andi", "ori")
_ONE = ("lsl", "rol", "lsr", "ror", "asr", "neg", "com", "inc", "dec", "swap", "tst", "clr")
_EDGES = [(0x00, 0x00), (0xFF, 0x01), (0x7F, 0x01), (0x80, 0x01), (0x80, 0x80), (0x08, 0x08), (0x00, 0xFF),
          (0x0F, 0x01), (0x10, 0x01), (0x01, 0x00), (0x7F, 0xFF), (0x80, 0x7F)]


def straight_line_code(seed: int = 11) -> list[str]:
    """The function `probe`: each operation on each operand pair, after SREG is set to a
    pattern (so the carry and Z going in vary too), then the result and SREG out to GPIOR1."""
    rng = np.random.default_rng(seed)
    pairs = _EDGES + [tuple(int(x) for x in rng.integers(0, 256, 2)) for _ in range(12)]
    lines = [".global probe", ".type probe, @function", "probe:", "push r16", "push r17", "push r28", "push r29",
             "clr r19"]

    def emit(setup, body, show):
        nonlocal lines
        for k, (a, b) in enumerate(pairs):
            flags = int(rng.integers(0, 64))   # C Z N V S H (I and T left clear)
            lines += [f"ldi r16, {a}", f"ldi r17, {b}", f"ldi r18, {flags}", "out 0x3f, r18", *setup, *body,
                      "in r0, 0x3f", "out 0x2a, r0", *[f"out 0x2a, r{r}" for r in show]]

    for op in _RR:   # (a product: r1:r0 to r21:r20 before IN takes r0)
        emit([], [f"{op} r16, r17", "movw r20, r0"] if op.startswith("mul") else [f"{op} r16, r17"],
             (16, 17, 20, 21) if op.startswith("mul") else (16,))
    for op in _IMM:
        emit([], [f"{op} r16, {int(rng.integers(0, 256))}"], (16,))
    for op in _ONE:
        emit([], [f"{op} r16"], (16,))
    emit(["mov r24, r16", "mov r25, r17"], ["adiw r24, 1"], (24, 25))
    emit(["mov r24, r16", "mov r25, r17"], ["sbiw r24, 3"], (24, 25))
    emit([], ["movw r20, r16", "mov r22, r17"], (20, 21, 22))
    # control flow both ways, memory, the stack, the flash: the cycles between the writes
    for a in (0x00, 0x80, 0x01):
        lines += [f"ldi r16, {a}", "tst r16", "breq 1f", "ldi r19, 1", "1:", "brmi 2f", "rjmp 3f", "2:",
                  "ldi r19, 2", "3:", "sbrc r16, 7", "ldi r19, 3", "sbrs r16, 0", "ldi r19, 4", "out 0x2a, r19",
                  "ldi r28, 0x00", "ldi r29, 0x06", "std Y+7, r16", "ldd r20, Y+7", "st Y+, r19", "ld r21, Y",
                  "push r20", "pop r22", "ldi r30, lo8(probe_table)", "ldi r31, hi8(probe_table)",
                  "lpm r23, Z+", "lpm r24, Z", "out 0x2a, r20", "out 0x2a, r21", "out 0x2a, r22", "out 0x2a, r23",
                  "out 0x2a, r24", "out 0x2a, r28"]
    lines += ["clr r1", "pop r29", "pop r28", "pop r17", "pop r16", "ret", ".size probe, .-probe"]
    return lines


def test_straight_line_code_gives_simavr_s_bytes_at_simavr_s_cycles():
    lines = straight_line_code()
    table = [0x34, 0x12, 0x78]
    source = ("#include <avr/io.h>\n#include <avr/pgmspace.h>\n"
              f"const unsigned char probe_table[] PROGMEM __attribute__((used)) = {{{', '.join(map(str, table))}}};\n"
              + asm_block(lines) + "extern void probe(void);\n"
              "int main(void) { GPIOR0 = 1; probe(); GPIOR0 = 9; for (;;) {} }\n")
    elf = build_elf("probe", source)
    run = emulator.run_cycles(elf, max_cycles=5_000_000, timeout_s=60.0, exit_on_marker=9)
    got = [(cycle, value) for cycle, value, reg in run.data if reg == 1]
    # the table's address in this ELF (LDI lo8/hi8 in the executor resolve to it)
    nm = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True).stdout
    address = next(int(f.split()[0], 16) for f in nm.splitlines() if f.endswith(" probe_table"))
    m = Machine(1)
    m.load_flash("probe_table", address, bytes(table))
    m.sp[:] = 0x8F0
    items = parse(lines)
    m.call(items, "probe", call_cycles=0)
    want = [(int(at[0]), int(v[0])) for a, _, v, at in m.io_writes if a == 0x2A]
    assert len(got) == len(want) > 1000
    assert [v for _, v in got] == [v for _, v in want]
    offset = got[0][0] - want[0][0]
    assert [c - offset for c, _ in got] == [c for c, _ in want]


# ------------------------------------------------------------------ 2. every variant of the steps
CONFIGS = [("lever_arm", False), ("lever_arm", True), ("damped_pendulum", False), ("damped_pendulum", True)]


def variant_firmware(variants, layout, cases, q_size: int, in_size: int, d_size: int, tables) -> str:
    """C for simavr: q's input bytes and d per case in flash; per variant and case, q is set,
    the variant called between markers 3 and 4, and q and the returned value go to GPIOR1."""
    ret = layout.returns[1]
    parts = ["#include <avr/io.h>", "#include <avr/pgmspace.h>", "#include <stdint.h>", "#include <string.h>",
             f"#define N_CASES {len(cases.q)}", f"#define Q_SIZE {q_size}", f"#define IN_SIZE {in_size}",
             f"#define D_SIZE {d_size}", f"#define N_VARIANTS {len(variants)}"]
    for name, values in tables:
        parts.append(f"const int16_t {name}[{len(values)}] PROGMEM __attribute__((used)) = "
                     f"{{{', '.join(map(str, values))}}};")
    parts.append(f"static const uint8_t case_q[N_CASES][IN_SIZE] PROGMEM = {{\n{c_bytes(cases.q)}\n}};")
    parts.append(f"static const uint8_t case_d[{len(cases.d)}][D_SIZE] PROGMEM = {{\n{c_bytes(cases.d)}\n}};")
    parts.append(f"static const uint8_t case_set[N_CASES] PROGMEM = {{{', '.join(map(str, cases.set))}}};")
    rtype = "int16_t" if ret == 2 else "int32_t"
    for k, step in enumerate(variants):
        parts.append(asm_block([".pushsection .text.kappa_v%d,\"ax\",@progbits" % k, *step.lines, ".popsection"]))
        parts.append(f"extern {rtype} kappa_v{k}(uint8_t *q, const uint8_t *d);")
    parts.append(f"static {rtype} (*const steps[N_VARIANTS])(uint8_t *, const uint8_t *) = "
                 f"{{{', '.join(f'kappa_v{k}' for k in range(len(variants)))}}};")
    parts.append(f"""static uint8_t q[Q_SIZE], d[D_SIZE];
int main(void)
{{
    for (uint8_t v = 0; v < N_VARIANTS; v++) {{
        for (uint16_t c = 0; c < N_CASES; c++) {{
            memset(q, 0, Q_SIZE);
            memcpy_P(q, case_q[c], IN_SIZE);
            memcpy_P(d, case_d[pgm_read_byte(&case_set[c])], D_SIZE);
            {rtype} (*step)(uint8_t *, const uint8_t *) = steps[v];
            GPIOR0 = 3;
            {rtype} u = step(q, d);
            GPIOR0 = 4;
            for (uint8_t k = 0; k < Q_SIZE; k++) {{
                GPIOR1 = q[k];
            }}
            for (uint8_t k = 0; k < {ret}; k++) {{
                GPIOR1 = (uint8_t)((uint32_t)u >> (8 * k));
            }}
        }}
    }}
    GPIOR0 = 9;
    for (;;) {{
    }}
}}""")
    return "\n".join(parts) + "\n"


class _Images:
    """The cases as memory images: q's input bytes, d per parameter set, the set of each case."""

    def __init__(self, layout, cases) -> None:
        q_inputs = [(o, n) for (b, o, n) in layout.inputs.values() if b != "d"]
        self.in_size = max(o + n for o, n in q_inputs)
        self.q_size = max([o + n for (b, o, n) in layout.outputs.values()] + [self.in_size])
        self.d_size = max(o + n for (b, o, n) in layout.inputs.values() if b == "d")
        self.q = np.zeros((len(cases), self.in_size), dtype=np.int64)
        for port, (base, offset, nbytes) in layout.inputs.items():
            if base != "d" and port in cases.feed:
                for k in range(nbytes):
                    self.q[:, offset + k] = (cases.feed[port] >> (8 * k)) & 0xFF
        self.set = cases.derived_set
        self.d = np.zeros((len(cases.sets), self.d_size), dtype=np.int64)
        derived = [(port, spec) for port, spec in layout.inputs.items() if spec[0] == "d"]
        for s in range(len(cases.sets)):
            rows = np.flatnonzero(self.set == s)
            if rows.size:
                for port, (base, offset, nbytes) in derived:
                    if port in cases.feed:
                        v = int(cases.feed[port][rows[0]])
                        for k in range(nbytes):
                            self.d[s, offset + k] = (v >> (8 * k)) & 0xFF


def _flash_bytes(step) -> int:
    return sum(2 * x.spec.words for x in step.items if isinstance(x, Ins))


@pytest.mark.parametrize("name, model", CONFIGS, ids=[f"{n}{'-model' if m else ''}" for n, m in CONFIGS])
def test_every_variant_gives_simavr_s_outputs_and_cycles(name, model):
    build = cached_build(load_spec(name), ControllerOptions(model_assisted=model))
    design = build.design
    program = design.chosen.program
    layout = step_layout(design, program, derived_formats(design, program))
    variants = [step for _, step in avr_asm.variants(program, layout, state_aliases(design))]
    every = bench_cases(build, checks=64, random_per_set=24)   # recorded 48, corners, 3 x 24 random
    images = _Images(layout, every)
    data_bytes = images.q.size + images.d.size + len(every) + sum(2 * len(v) for _, v in variants[0].tables)
    budget = FLASH_BYTES - 2500 - data_bytes   # vectors, start-up, main, memcpy_P
    batches, batch, used = [], [], 0
    for step in variants:
        if batch and used + _flash_bytes(step) > budget:
            batches.append(batch)
            batch, used = [], 0
        batch.append(step)
        used += _flash_bytes(step)
    batches.append(batch)
    call_overheads = set()
    checked = 0
    for b, batch in enumerate(batches):
        steps = [step.renamed(f"kappa_v{k}") for k, step in enumerate(batch)]
        source = variant_firmware(steps, layout, images, images.q_size, images.in_size, images.d_size,
                                  batch[0].tables)
        elf = build_elf(f"{name}{'-model' if model else ''}-{b}", source)
        run = emulator.run_cycles(elf, max_cycles=500_000_000, timeout_s=600.0, exit_on_marker=9)
        assert run.state == "done", run.state
        out = np.array([v for _, v, reg in run.data if reg == 1], dtype=np.int64)
        per_call = images.q_size + layout.returns[1]
        out = out.reshape(len(batch), len(every), per_call)
        starts = [c for c, v in run.markers if v == 3]
        ends = [c for c, v in run.markers if v == 4]
        simavr_cycles = (np.array(ends) - np.array(starts)).reshape(len(batch), len(every))
        for k, step in enumerate(batch):
            ex = run_step(step, layout, every.feed, garbage_seed=None)
            q_bytes = ex.machine.data[0x100:0x100 + images.q_size].T.astype(np.int64)
            ret = (ex.returned[:, None] >> (8 * np.arange(layout.returns[1]))) & 0xFF
            want = np.hstack([q_bytes, ret])
            bad = np.flatnonzero(np.any(out[k] != want, axis=1))
            assert bad.size == 0, (b, k, bad[:5], every.kind[bad[:5]])
            call_overheads |= set((simavr_cycles[k] - ex.cycles).tolist())
            checked += len(every)
    assert len(call_overheads) == 1, call_overheads   # the executor's count, plus the same call every time
    assert 3 <= call_overheads.pop() <= 16
    assert checked == len(variants) * len(every)
