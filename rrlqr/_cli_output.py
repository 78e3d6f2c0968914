"""What the ``rrlqr`` sub-commands share for their output: the progress bar on stderr, strict JSON.

Kept apart from :mod:`rrlqr.cli` (which registers the sub-commands of :mod:`rrlqr._cli_tune`,
:mod:`rrlqr._cli_compare` and :mod:`rrlqr._cli_montecarlo`), so that those modules use it without
importing the command line that imports them.
"""

from __future__ import annotations

import math
import sys
from typing import Any

__all__ = ["json_number", "jsonable", "progress_bar"]


def progress_bar(total: int, desc: str):
    """A tqdm progress bar on stderr."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True, mininterval=0.2)


def json_number(x: float | None) -> float | None:
    """``x`` as a JSON number: ``None`` for a missing or non-finite one."""
    return None if x is None or not math.isfinite(x) else float(x)


def jsonable(obj: Any) -> Any:
    """``obj`` with every non-finite float (at any depth) replaced by ``None``: strict JSON."""
    if isinstance(obj, float):
        return json_number(obj)
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj
