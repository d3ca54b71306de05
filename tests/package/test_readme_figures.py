"""The READMEs' figures cannot drift from what they quote (issue #23, item 7).

1. Every `<!-- bench: KEY -->TEXT<!-- /bench -->` marker names a key of docs/bench.json (the
   bench output the READMEs were last filled from by scripts/readme_figures.py) and its TEXT is
   the script's rendering of that value.
2. Every other figure in a README sentence names the command that reproduces it. A figure, for
   this heuristic: a number followed by cycles, bytes / B / KB, %, Hz / kHz / MHz, ns / µs / ms / s
   or x 2^-24; and, for counts compared without repeating the unit, an integer of three digits or
   more followed by a comma, a semicolon, a colon, a parenthesis or a word such as "against",
   "for", "on" ("3366 for the float32 step"), or a decimal followed by "vs" or "against". A sentence names a command when one of its code spans starts with `kappa `,
   `make `, `python `, `pytest ` or is a test id or test file (`tests/.../test_x.py::name`, which
   must exist). Code blocks, code spans and markers are not searched. DEFINITIONS lists the few
   numbers that are settings or constants, not measurements; nothing else is exempt.

The heuristic checks that a command is there, not that it is the right one: that is for review.
"""

import importlib.util
import json
import re

import pytest

from support import REPO

_spec = importlib.util.spec_from_file_location("readme_figures", REPO / "scripts" / "readme_figures.py")
readme_figures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(readme_figures)

#: numbers with a unit that are definitions (a clock, a rate, a setting, a window, a date), not
#: measurements: each is what the sentence sets or assumes, so no command reproduces it
DEFINITIONS = {
    "16 MHz": "the UNO's clock",
    "500 Hz": "the firmware's default control rate",
    "1 kHz": "the fastest control rate the spec allows (sample_time's minimum)",
    "100 Hz": "the telemetry rate of the bench's heaviest period",
    "400 kHz": "the MPU-6050's TWI clock",
    "20 kHz": "the H-bridge PWM frequency (Timer1)",
    "50 Hz": "the paper's gyro rate",
    "20 %": "the arm lengths' declared uncertainty (the paper's figs. 10-13)",
    "60 s": "KAPPA_SPEC_TIMEOUT's default",
    "0.2 s": "the paper's prediction time h",
    "2 s": "fig. 13's start-up window",
    "20 s": "fig. 13's duration",
    "10 s": "the bench's closed-loop run",
    "5 ms": "what DEBUG stall adds to one period",
    "16 ms": "optiboot's timeout after avrdude's last command",
    "512-byte": "the ATmega328P's smallest boot section with BOOTSZ",
    "2006": "a cited paper's year",
    "2024": "a cited paper's year",
}

UNIT = r"(?:cycles?|bytes?|B|KB|kB|%|[kM]?Hz|ns|µs|us|ms|s|x 2\^-24)"
WITH_UNIT = re.compile(r"(?<![\w.^-])\d[\d,]*(?:\.\d+)?(?:-\d[\d,]*(?:\.\d+)?)?[ -]" + UNIT + r"(?![\w^])")
BARE = re.compile(r"(?<![\w.^/-])(\d{3,}(?:-\d{3,})?)(?=[,;:)]|$| \(| (?:against|for|on|of|in|to|and|or|vs|with|at)\b)"
                  r"|(?<![\w.^/-])(\d+\.\d+)(?= (?:vs|against)\b)")
CODE_SPAN = re.compile(r"`([^`]+)`")
COMMAND = re.compile(r"^(?:kappa|make|python3?|pytest|\.venv/bin/\w+)\s|^tests/[\w/]+\.py")
TEST_ID = re.compile(r"(tests/[\w/]+\.py)(?:::(\w+))?")
SENTENCE_END = re.compile(r"(?:(?<=[.!?])|(?<=[.!?]\)))\s+(?=[A-Z(`])")
FENCE = re.compile(r"^\s*```")


def blocks(text: str) -> list[str]:
    """Paragraphs, list items, table rows and headings, each joined into one line; fenced and
    indented code blocks left out."""
    out, current, in_fence = [], [], False
    for line in text.splitlines():
        if FENCE.match(line):
            in_fence = not in_fence
            continue
        if in_fence or (line.startswith("    ") and not current):   # code, not a paragraph's next line
            continue
        stripped = line.strip()
        if not stripped or re.match(r"[-*] |\d+\. |#|\|", stripped):
            if current:
                out.append(" ".join(current))
            current = []
            if re.match(r"#|\|", stripped):
                out.append(stripped)
                continue
        if stripped:
            current.append(stripped)
    if current:
        out.append(" ".join(current))
    return out


def sentences(block: str) -> list[str]:
    return [s for s in SENTENCE_END.split(block) if s]


def figures(sentence: str) -> list[str]:
    """The figures of a sentence outside its code spans and markers (see the module docstring)."""
    text = CODE_SPAN.sub(" ", readme_figures.MARKER.sub(" ", sentence))
    found = WITH_UNIT.findall(text)
    found += [m[1] or m[2] for m in BARE.finditer(text)]
    return [f for f in found if f not in DEFINITIONS]


def commands(sentence: str) -> list[re.Match]:
    return [m for m in (COMMAND.match(span) for span in CODE_SPAN.findall(sentence)) if m]


def untagged_figures(doc) -> list[str]:
    problems = []
    for block in blocks(doc.read_text()):
        for sentence in sentences(block):
            found = figures(sentence)
            if found and not commands(sentence):
                problems.append(f"{doc.relative_to(REPO)}: {', '.join(found)} in: {sentence[:160]}")
    return problems


@pytest.fixture(scope="module")
def bench():
    return json.loads((REPO / "docs" / "bench.json").read_text())


def test_the_documents_are_the_readmes_and_the_method():
    names = {str(p.relative_to(REPO)) for p in readme_figures.documents()}
    assert {"README.md", "firmware/README.md", "docs/method.md"} <= names
    assert all(n.endswith(".md") and ("README" in n or n in readme_figures.OTHER_DOCS) for n in names)


def test_docs_bench_json_says_where_and_when_it_was_measured(bench):
    about = bench["about"]
    assert about["command"] == "kappa bench --json"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\dZ", about["date"])
    assert "wall-clock" in about["note"].lower() and about["machine"]
    assert {"avr", "host", "generate", "nmpc"} <= set(bench)
    assert "skipped" not in bench["avr"], "docs/bench.json must come from a run with simavr and avr-gcc"


def test_every_marker_is_the_bench_value_it_names(bench):
    markers, problems = {}, []
    for doc in readme_figures.documents():
        text = doc.read_text()
        markers[doc.relative_to(REPO).as_posix()] = len(readme_figures.MARKER.findall(text))
        problems += [f"{doc.relative_to(REPO)}: {p}" for p in readme_figures.check(text, bench)]
        assert "<!-- bench:" not in readme_figures.MARKER.sub("", text), f"{doc.name}: a marker not closed on its line"
    assert markers["README.md"] and markers["firmware/README.md"], markers   # the cycle counts they quote
    assert not problems, "\n".join(problems + ["run: python scripts/readme_figures.py --from docs/bench.json"])


def test_every_other_figure_names_the_command_that_reproduces_it():
    problems = []
    for doc in readme_figures.documents():
        problems += untagged_figures(doc)
    assert not problems, "\n".join(problems)


def test_the_tests_named_beside_figures_exist():
    for doc in readme_figures.documents():
        for block in blocks(doc.read_text()):
            for sentence in sentences(block):
                if not figures(sentence):
                    continue
                for command in commands(sentence):
                    for path, name in TEST_ID.findall(command.string):
                        assert (REPO / path).exists(), f"{doc.name}: {path} does not exist"
                        if name:
                            assert re.search(rf"^def {name}\(", (REPO / path).read_text(), re.M), \
                                f"{doc.name}: no test {name} in {path}"


def test_the_check_sees_drift_and_unknown_keys(bench):
    key = "avr.float_step_cycles.max"
    right = readme_figures.render(readme_figures.lookup(bench, key))
    text = f"at most <!-- bench: {key} -->{int(right) + 1}<!-- /bench --> cycles, <!-- bench: avr.no_such -->1<!-- /bench -->"
    problems = readme_figures.check(text, bench)
    assert len(problems) == 2 and "avr.float_step_cycles.max reads" in problems[0] and "unknown key avr.no_such" in problems[1]
    filled, unknown = readme_figures.fill(text, bench)
    assert f"-->{right}<!--" in filled and unknown == ["unknown key avr.no_such"]
    assert readme_figures.check(filled, bench) == ["line 1: unknown key avr.no_such"]


def test_filling_from_an_output_without_the_keys_writes_nothing(tmp_path, capsys):
    before = {doc: doc.read_text() for doc in readme_figures.documents()}
    bench_json = readme_figures.BENCH_JSON.read_text()
    partial = tmp_path / "bench.json"
    partial.write_text(json.dumps({"avr": {"skipped": "missing simavr"}, "host": {}}))
    assert readme_figures.main(["--from", str(partial)]) == 1
    assert "unknown key avr." in capsys.readouterr().err
    assert {doc: doc.read_text() for doc in before} == before and readme_figures.BENCH_JSON.read_text() == bench_json


def test_render_and_lookup():
    data = {"a": {"n": 3366, "r": 0.17534, "pair": [579, 598]}}
    assert readme_figures.render(readme_figures.lookup(data, "a.n")) == "3366"
    assert readme_figures.render(readme_figures.lookup(data, "a.r"), ".2f") == "0.18"
    assert readme_figures.render(readme_figures.lookup(data, "a.pair.1")) == "598"
    with pytest.raises(readme_figures.MissingKey):
        readme_figures.lookup(data, "a.pair.2")


def test_the_heuristic_finds_an_untagged_figure_and_accepts_a_tagged_one():
    assert figures("The step takes 590 cycles, 982 for the C step.") == ["590 cycles", "982"]
    assert figures("It is 2.1 % of the error and 0.0081 vs 0.0086 rad.") == ["2.1 %", "0.0081"]
    assert figures("At 1 kHz in a 512-byte boot section, eq. 41 (2024).") == []
    assert figures("<!-- bench: avr.x -->590<!-- /bench --> cycles; `kappa bench` 1200 B") == ["1200 B"]
    assert commands("590 cycles (`kappa bench`).") and commands("(`tests/fixed/test_closed_loop.py::test_x`)")
    assert not commands("590 cycles (`codegen/fixed/avr_asm.py`).")
