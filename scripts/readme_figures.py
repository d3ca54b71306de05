"""Fill the figures the READMEs quote from `kappa bench --json`, so they are always the bench's.

A figure the bench measures is written in a README between two HTML comments, which Markdown
renders as nothing:

    takes at most <!-- bench: avr.float_period_cycles_max -->9357<!-- /bench --> of its ...
    <!-- bench: avr.fixed_to_float .2f -->0.18<!-- /bench -->

The key is the dotted path into the bench's JSON (`avr.fixed_step_path_cycles.1` is the second
item of that list); the optional format is a Python format spec (default: integers as they are,
other numbers with `g`). A marker must sit on one line and not inside a code span.

    python scripts/readme_figures.py                   # run `kappa bench --json`, save docs/bench.json, fill
    python scripts/readme_figures.py --from run.json   # fill from a saved bench output (and save it)
    python scripts/readme_figures.py --check           # docs/bench.json against the READMEs; exit 1 on drift

`--check` changes nothing: it lists every marker whose text is not the JSON's rendering and every
key the JSON does not have. Filling writes nothing while any marker's key is missing.
docs/bench.json is the bench output the READMEs were last filled from, with an "about" object
(date, commit, machine, toolchain, note) the bench itself does not write.
tests/package/test_readme_figures.py runs the check and also looks for figures left outside
markers. Figures the bench does not measure carry the command that reproduces them instead.
Why a script and not a template engine: the READMEs stay plain Markdown that people edit, and
only the marked numbers are rewritten in place.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BENCH_JSON = REPO / "docs" / "bench.json"
#: folders that are not the project's own documents
SKIP_DIRS = {".git", ".venv", "build", ".pio", "node_modules", "report", "__pycache__"}
#: documents that are not named README*.md but quote figures the same way
OTHER_DOCS = ("docs/method.md",)
#: the note saved with the bench output: what its numbers are worth
MACHINE_NOTE = ("Cycle counts are exact simavr counts. The step's (on the recorded inputs, and over the closed "
                "loop) are the same on every run (and machine, with the same avr-gcc); the control period's (avr.*_period_*) are not: the "
                "emulated board runs against the host in real time (heartbeat, parameter and telemetry traffic), "
                "and their maxima moved by some tens of cycles from run to run (9357 and 9413 float, 7846 and 7802 fixed in two runs on 22 Dec 2026). "
                "Wall-clock numbers (host.float_step_ns, generate.*_s, nmpc.*) were measured on a 2-core machine "
                "shared with other engineers' jobs, so they are inflated and noisy: quote them only as ratios "
                "measured side by side in one run, never as absolute times.")

MARKER = re.compile(r"<!-- bench: (?P<key>[\w.-]+)(?: (?P<fmt>[^ ]+))? -->(?P<text>.*?)<!-- /bench -->")


class MissingKey(KeyError):
    """A marker names a key the bench output does not have."""


def documents(root: Path = REPO) -> list[Path]:
    """Every README*.md of the repository (outside build and tool folders) and OTHER_DOCS."""
    found = [p for p in root.rglob("README*.md")
             if not SKIP_DIRS.intersection(p.relative_to(root).parts[:-1])
             and not any(part.startswith(".") for part in p.relative_to(root).parts[:-1])]
    found += [root / d for d in OTHER_DOCS if (root / d).exists()]
    return sorted(set(found))


def lookup(data, key: str):
    """data["avr"]["float_step_cycles"] for "avr.float_step_cycles"; integers index lists."""
    value = data
    for part in key.split("."):
        try:
            value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise MissingKey(key) from None
    return value


def render(value, fmt: str | None = None) -> str:
    """How a marker shows a value: `fmt` as a Python format spec, else integers as they are and
    other numbers with `g` (a bool or a string as it is)."""
    if fmt:
        return format(value, fmt)
    if isinstance(value, float):
        return format(value, "g")
    return str(value)


def fill(text: str, data) -> tuple[str, list[str]]:
    """`text` with every marker's text set from `data`, and the problems (unknown keys, values
    that are not numbers). A marker with an unknown key is left as it is."""
    problems: list[str] = []

    def one(match: re.Match) -> str:
        key, fmt = match["key"], match["fmt"]
        try:
            value = lookup(data, key)
        except MissingKey:
            problems.append(f"unknown key {key}")
            return match[0]
        if isinstance(value, (dict, list)):
            problems.append(f"{key} is not a number (a {type(value).__name__})")
            return match[0]
        fmt_part = f" {fmt}" if fmt else ""
        return f"<!-- bench: {key}{fmt_part} -->{render(value, fmt)}<!-- /bench -->"

    return MARKER.sub(one, text), problems


def check(text: str, data) -> list[str]:
    """Problems of one document: markers whose text is not the rendering, and unknown keys."""
    problems = []
    for line_no, line in enumerate(text.splitlines(), 1):
        for match in MARKER.finditer(line):
            try:
                want = render(lookup(data, match["key"]), match["fmt"])
            except MissingKey:
                problems.append(f"line {line_no}: unknown key {match['key']}")
                continue
            if match["text"] != want:
                problems.append(f"line {line_no}: {match['key']} reads {match['text']!r}, the bench says {want!r}")
    return problems


def about(note: str, measured: float | None = None) -> dict:
    """Where and when a bench output was measured (saved with it in docs/bench.json); `measured`:
    a POSIX time (a saved output's modification time), else now."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
    when = datetime.datetime.fromtimestamp(measured, datetime.timezone.utc) if measured else \
        datetime.datetime.now(datetime.timezone.utc)
    return {"date": when.strftime("%Y-%m-%dT%H:%MZ"),
            "command": "kappa bench --json", "commit": commit.stdout.strip() or None,
            "machine": f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores, "
                       f"Python {platform.python_version()}",
            "toolchain": _avr_gcc_version(), "note": note}


def _avr_gcc_version() -> str | None:
    """The compiler the cycle counts depend on (avr-gcc -dumpversion), None where it is missing."""
    try:
        done = subprocess.run(["avr-gcc", "-dumpversion"], capture_output=True, text=True)
    except OSError:
        return None
    return f"avr-gcc {done.stdout.strip()}" if done.returncode == 0 else None


def run_bench() -> dict:
    """`kappa bench --json` in this interpreter's environment (minutes)."""
    cmd = [sys.executable, "-m", "kappa.host.cli", "bench", "--json"]
    done = subprocess.run(cmd, cwd=REPO, stdout=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise SystemExit(f"readme_figures: kappa bench --json exited {done.returncode}")
    return json.loads(done.stdout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--from", dest="source", type=Path,
                        help="a saved `kappa bench --json` output (default: run the bench; with --check: docs/bench.json)")
    parser.add_argument("--check", action="store_true", help="change nothing; list drift and unknown keys, exit 1 if any")
    parser.add_argument("--note", default=MACHINE_NOTE, help="the note saved in docs/bench.json's \"about\"")
    args = parser.parse_args(argv)

    if args.source is None and args.check:
        args.source = BENCH_JSON
    try:
        data = json.loads(args.source.read_text()) if args.source else run_bench()
    except (OSError, ValueError) as exc:
        print(f"readme_figures: cannot read {args.source}: {exc}", file=sys.stderr)
        return 2
    if not isinstance(data, dict):
        print(f"readme_figures: {args.source} is not a bench output (not a JSON object)", file=sys.stderr)
        return 2

    if args.check:
        status = 0
        for doc in documents():
            for problem in check(doc.read_text(), data):
                print(f"{doc.relative_to(REPO)}: {problem}")
                status = 1
        return status

    if "about" not in data:
        data = {"about": about(args.note, args.source.stat().st_mtime if args.source else None), **data}
    filled, problems = {}, []
    for doc in documents():
        filled[doc], found = fill(doc.read_text(), data)
        problems += [f"{doc.relative_to(REPO)}: {p}" for p in found]
    if problems:   # nothing written: docs/bench.json stays the output the READMEs came from
        if args.source is None:
            kept = Path(tempfile.mkstemp(prefix="kappa-bench-", suffix=".json")[1])
            kept.write_text(json.dumps(data, indent=1) + "\n")
            problems.append(f"readme_figures: the bench output is in {kept}")
        print("\n".join(problems + ["readme_figures: nothing written"]), file=sys.stderr)
        return 1
    if args.source is None or args.source.resolve() != BENCH_JSON:
        BENCH_JSON.write_text(json.dumps(data, indent=1) + "\n")
    for doc, text in filled.items():
        if text != doc.read_text():
            doc.write_text(text)
            print(f"filled {doc.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
