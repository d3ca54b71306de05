"""codegen.c_format: what a spec's text becomes in C, checked by compiling it.

Comments and string literals are compiled with the host build's flags (gcc -std=c99 -Wall
-Wextra -Werror -pedantic, as codegen.host_library) and run: a comment made of hostile text must
neither end early nor warn, and a string literal must hold exactly the text's UTF-8 bytes.
"""

from __future__ import annotations

import shutil
import subprocess

import pytest

from kappa.codegen.c_format import (c_comment, c_float, c_identifier, c_int, c_macro, c_string, is_c_identifier,
                                    unique_names)
from kappa.codegen.errors import SpecError

HOSTILE = [
    "plain text", "ends */ a comment", "opens /* another", "*/*/ /**/", "a\nline\rbreak\ttab",
    'quotes " and \\ backslash', "trigraph ??/ and ??= and ???", "degrees \u00b0 and \u03b7 / b",
    "\x01 control \x7f", "trailing backslash \\", "?", "",
]


@pytest.fixture(scope="module")
def gcc():
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed (apt-get install gcc)")
    return "gcc"


def test_hostile_text_in_comments_and_strings_compiles_and_round_trips(gcc, tmp_path):
    lines = ["#include <stdio.h>", "int main(void)", "{"]
    for text in HOSTILE:
        lines.append(f"    /* {c_comment(text)} */")
        lines.append(f"    fputs({c_string(text)}, stdout); /* {c_comment(text)} */")
        lines.append('    fputs("\\n--\\n", stdout);')
    lines += ["    return 0;", "}"]
    source = tmp_path / "text.c"
    source.write_text("\n".join(lines) + "\n")
    exe = tmp_path / "text"
    build = subprocess.run([gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", str(source), "-o", str(exe)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(exe)], capture_output=True, check=True).stdout
    assert out.split(b"\n--\n")[:-1] == [t.encode("utf-8") for t in HOSTILE]


def test_comments_stay_on_one_line_and_keep_ordinary_text():
    assert c_comment("gain on e = y - r (eq. 12)") == "gain on e = y - r (eq. 12)"
    for text in HOSTILE:
        out = c_comment(text)
        assert "*/" not in out and "/*" not in out and "??" not in out and "\n" not in out and "\r" not in out


def test_names_and_literals():
    assert c_macro("torque_limit") == "TORQUE_LIMIT" and c_macro("a-b c") == "A_B_C"
    assert c_identifier("eta_over_b") == "eta_over_b"
    for bad in ("2x", "int", "a-b", "", "bool"):
        assert not is_c_identifier(bad)
        with pytest.raises(SpecError, match="not a C identifier"):
            c_identifier(bad)
    assert c_float(-0.98) == "(-0.98f)" and c_float(2.0) == "2.0f"
    assert c_int(-12, 16) == "((int16_t)-12)" and c_int(-(1 << 31), 32) == "((int32_t)(-2147483647L - 1L))"


def test_unique_names_keep_names_and_never_repeat_one():
    names = unique_names(["innovation", None, "u", "innovation", "t1"], ["t0", "t1", "t2", "t3", "t4"], reserved=("u",))
    assert names == ["innovation", "t1", "u_2", "innovation_2", "t1_2"]
    assert len(set(names)) == len(names)
