"""Writing an output file so that a reader never sees half of it: a temporary name, then a rename.

One small function, so the host's shared helper can take its place later.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable


def replace_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call write(tmp) for a temporary file beside `path`, then rename it to `path`.

    If `write` fails, the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        write(tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
