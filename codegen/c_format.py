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
    """`text` made safe inside a one-line C block comment, whatever characters it holds.

    Control characters (newlines too) become spaces; "*/" and "/*" get a space between their
    characters (the comment cannot end early, and -Wcomment has nothing to say); "??" gets one too
    (no trigraph); a backslash is never last (no line splice); anything outside printable ASCII
    is written <U+XXXX>, so generated files stay ASCII (no bidi controls, no encoding questions).
    """
    text = "".join(ch if " " <= ch <= "~" else " " if ch.isspace() or ord(ch) < 32 or ord(ch) == 127
                   else f"<U+{ord(ch):04X}>" for ch in str(text))
    text = re.sub(r"/(?=\*)", "/ ", text)
    text = re.sub(r"\*(?=/)", "* ", text)
    text = re.sub(r"\?(?=\?)", "? ", text)
    return text + " " if text.endswith("\\") else text


_C_ESCAPES = {"\\": "\\\\", '"': '\\"', "?": "\\?", "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def c_string(text: str) -> str:
    """A C string literal holding `text` exactly (UTF-8), in printable ASCII: quotes, backslashes,
    ? (trigraphs) and control characters escaped, other bytes as three-digit octal escapes (a hex
    escape would swallow the hex digits after it)."""
    out = []
    for ch in str(text):
        if ch in _C_ESCAPES:
            out.append(_C_ESCAPES[ch])
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            out.extend(f"\\{byte:03o}" for byte in ch.encode("utf-8"))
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
