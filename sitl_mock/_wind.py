"""The multirotor's wind as the options give it (``--wind``, a change's ``wind``): :func:`parse_wind`."""

from __future__ import annotations

import math

__all__ = ["parse_wind"]


def parse_wind(spec: str) -> tuple[str, tuple[float, ...]]:
    """``none``, ``constant:N,E,D`` (m/s) or ``dryden:MEAN_M_S`` -> (kind, numbers).

    Raises
    ------
    ValueError
        Another form, non-finite numbers or a negative mean speed.
    """
    text = spec.strip() if isinstance(spec, str) else ""
    kind, _, rest = text.partition(":")
    try:
        nums = tuple(float(v) for v in rest.split(",")) if rest else ()
    except ValueError:
        nums = (math.nan,)
    ok = ((kind == "none" and not rest) or (kind == "constant" and len(nums) == 3)
          or (kind == "dryden" and len(nums) == 1 and nums[0] >= 0))
    if not ok or not all(math.isfinite(v) for v in nums):
        raise ValueError(f"wind must be 'none', 'constant:N,E,D' (m/s) or 'dryden:MEAN_M_S', got {spec!r}")
    return kind, nums
