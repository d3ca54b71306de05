"""C naming and formatting shared by every back end: macros, identifiers, comments, literals.

Everything a generated C file spells out from a spec (a tunable's macro, a doc string in a
comment, the spec's name in a string literal, a float or integer constant) goes through one of
these functions, so the float and the fixed-point back end name and escape things the same way.
Written by hand because they encode this project's conventions (macro spelling, the shortest
float32 literal) and the few C rules that bite generated text: a comment must not close early or
open a nested one (gcc -Wall warns on `/*` inside a comment, and the host build uses -Werror), a
string literal must escape quotes, backslashes, control characters and `??` (trigraphs are on
under -std=c99).
"""

from __future__ import annotations

import math
import re

import numpy as np

from kappa.codegen.errors import SpecError

FLOAT32_MAX = float(np.finfo(np.float32).max)

#: C99 keywords and the names a generated function body must not shadow
C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if inline int
long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary bool true false
""".split())

_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def c_macro(name: str) -> str:
    """A C macro name from a spec name (both back ends name their constants this way)."""
    return re.sub(r"[^A-Za-z0-9]+", "_", name).upper()


def is_c_identifier(name: str) -> bool:
    """name is a valid C identifier that is not a keyword (nor bool/true/false)."""
    return bool(_IDENTIFIER.match(name)) and name not in C_KEYWORDS


def c_identifier(name: str, what: str = "name") -> str:
    """`name` itself if it can name a C variable; SpecError otherwise (names are never mangled
    silently: a name in the C is the name in the controller)."""
    if not is_c_identifier(name):
        raise SpecError(f"{what} {name!r} is not a C identifier (letters, digits and _, not a keyword)")
    return name


def c_comment(text: str) -> str:
    """Text that is safe inside a one-line C block comment: `*/` and `/*` are broken apart (one
    would end the comment, the other makes gcc -Wcomment warn), line breaks become spaces and
    `??` gets a space (no trigraph)."""
    text = re.sub(r"[\r\n\t\v\f]", " ", str(text))
    while "*/" in text or "/*" in text:
        text = text.replace("*/", "* /").replace("/*", "/ *")
    while "??" in text:
        text = text.replace("??", "? ?")
    return text


def c_string(text: str) -> str:
    """A C string literal with the bytes of `text` (UTF-8): quotes, backslashes, control and
    non-ASCII bytes escaped (octal, so no following digit can extend the escape), `?` after `?`
    escaped (no trigraph)."""
    out = []
    previous = ""
    for byte in str(text).encode("utf-8"):
        ch = chr(byte)
        if ch in ('"', "\\"):
            out.append("\\" + ch)
        elif ch == "?" and previous == "?":
            out.append("\\?")
        elif 0x20 <= byte < 0x7F:
            out.append(ch)
        else:
            out.append(f"\\{byte:03o}")
        previous = ch
    return '"' + "".join(out) + '"'


def c_float(value: float, what: str = "constant") -> str:
    """The shortest C float literal that rounds to float32(value): 42.918455f, 1e-09f, (-0.98f)."""
    value = float(value)
    if not math.isfinite(value) or abs(value) > FLOAT32_MAX:
        raise SpecError(f"{what} {value!r} has no float32 value")
    text = str(np.float32(value))
    if "e" not in text and "." not in text and "inf" not in text:
        text += ".0"
    if text.startswith("-"):
        return f"({text}f)"
    return f"{text}f"


def c_float_toward_zero(value: float, what: str = "constant") -> str:
    """Like `c_float`, but the float32 nearest `value` that is not farther from zero than it.

    For bounds that must hold in real numbers: 0.98 rounds to 0.98000002f, toward zero to
    0.97999996f, which never exceeds the bound it stands for.
    """
    f = np.float32(value)
    if abs(float(f)) > abs(float(value)):
        f = np.nextafter(f, np.float32(0.0))
    return c_float(float(f), what)


def c_int(value: int, w: int) -> str:
    """An integer literal of type int{w}_t: ((int16_t)-12), ((int32_t)123456L)."""
    if w == 16:
        return f"((int16_t){value})"
    if value == -(1 << 31):
        return "((int32_t)(-2147483647L - 1L))"
    return f"((int32_t){value}L)"


def unique_names(names: list[str | None], fallback: list[str], reserved: tuple[str, ...] | list[str] = ()) -> list[str]:
    """One C name per value: its own name where it has one, else its fallback (a numbered
    temporary). A name that repeats, or that is reserved (already in scope) or some other
    value's fallback, gets _2, _3, ...: never two alike."""
    taken = set(reserved) | {f for f, n in zip(fallback, names) if not n}
    out, seen = [], set()
    for name, other in zip(names, fallback):
        candidate = name or other
        if name:
            k = 2
            while candidate in seen or candidate in taken:
                candidate, k = f"{name}_{k}", k + 1
        seen.add(candidate)
        out.append(candidate)
    return out
