"""Input validation shared by every room: the one place where user input becomes checked numbers.

The core converts every matrix and positive setting it is given with these helpers, and the other rooms
(``offboard``, ``sitl_mock``) use them for their own options, so that a bad value always gives the same
one-line ``ValueError`` naming the argument, what was expected and what was found.

Examples
--------
>>> from rrlqr.validation import as_positive_scalar
>>> as_positive_scalar("rate_hz", "50")
Traceback (most recent call last):
...
ValueError: rate_hz must be a finite number > 0, got '50'
>>> as_positive_scalar("beta", 1.2, greater_than=1.0)
1.2
"""

import difflib
from collections.abc import Iterable

from ._validation import as_matrix, as_positive_scalar, as_vertex_stack

__all__ = ["MissingExtraError", "as_matrix", "as_positive_scalar", "as_vertex_stack", "closest",
           "unknown_choice"]


class MissingExtraError(ImportError):
    """An optional extra (``lmi``, ``sim``, ``logs``, ...) that the requested work needs is not installed.

    The message names the extra and how to install it; the command-line tools exit with code 4.
    """


def closest(name: str, choices: Iterable[str]) -> str | None:
    """The choice most similar to ``name`` (a likely typo of it), or ``None`` when none is close.

    Examples
    --------
    >>> closest("quadrotr", ["px4", "quadrotor"])
    'quadrotor'
    >>> closest("xyz", ["px4", "quadrotor"]) is None
    True
    """
    found = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return found[0] if found else None


def unknown_choice(kind: str, name: str, choices: Iterable[str], *, also: str = "") -> ValueError:
    """A one-line ``ValueError`` for an unknown ``name``, suggesting the closest of ``choices``.

    Parameters
    ----------
    kind : str
        What is unknown (``"example"``, ``"vehicle model"``).
    name : str
        What was given.
    choices : iterable of str
        The valid names.
    also : str, optional
        What else would be accepted (e.g. ``"or a model file (.json, .toml)"``).

    Examples
    --------
    >>> str(unknown_choice("vehicle model", "quadrotr", ["px4", "quadrotor"]))
    "unknown vehicle model 'quadrotr': did you mean 'quadrotor'? (choose one of px4, quadrotor)"
    """
    choices = list(choices)
    guess = closest(name, choices)
    hint = f": did you mean {guess!r}?" if guess else ""
    tail = f" {also}" if also else ""
    return ValueError(f"unknown {kind} {name!r}{hint} (choose one of {', '.join(choices)}{tail})")
