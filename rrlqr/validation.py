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
from collections.abc import Iterable, Mapping
from typing import Any

from ._validation import as_matrix, as_positive_scalar, as_vertex_stack

__all__ = ["MissingExtraError", "as_matrix", "as_positive_scalar", "as_vertex_stack", "check_keys", "closest",
           "closest_key", "unknown_choice"]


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


def closest_key(name: str, known: Iterable[str], *, aliases: Mapping[str, str] | None = None) -> str | None:
    """The key of ``known`` that ``name`` most likely means, or ``None``.

    Tried in order: ``aliases`` (another name for a key, e.g. the paper's ``mu_bar`` for ``mu``), the same
    key in another case (``f0`` for ``F0``), the closest spelling (:func:`closest`, case ignored), and a
    key sharing a word of ``name`` (words split at ``_``: ``mass`` for ``mass_scale``; the closest
    spelling among several).

    Examples
    --------
    >>> closest_key("mu_bar", ["mu", "beta", "form"])
    'mu'
    >>> closest_key("q", ["Q", "R"])
    'Q'
    >>> closest_key("mass", ["mass_scale", "drag_scale"])
    'mass_scale'
    >>> closest_key("wind", ["mu", "beta"]) is None
    True
    """
    known = list(known)
    if aliases and aliases.get(name) in known:
        return aliases[name]
    by_lower = {k.lower(): k for k in known}
    if name.lower() in by_lower:
        return by_lower[name.lower()]
    guess = closest(name.lower(), by_lower)
    if guess is not None:
        return by_lower[guess]
    words = {w for w in name.lower().split("_") if w}
    sharing = [k for k in known if words & {w for w in k.lower().split("_") if w}]
    if not sharing:
        return None
    return max(sharing, key=lambda k: difflib.SequenceMatcher(None, name.lower(), k.lower()).ratio())


def check_keys(mapping: Mapping[str, Any], known: Iterable[str], *, where: str,
               aliases: Mapping[str, str] | None = None) -> None:
    """Refuse a mapping read from a file (model, family, airframe file) that has a key no reader knows.

    The one rule for every file of settings: a key that is not known is an error, never ignored, and the
    message suggests the key it most likely means (:func:`closest_key`).

    Parameters
    ----------
    mapping : mapping of str to anything
        The table as read (its keys are checked, not its values).
    known : iterable of str
        The keys the reader understands.
    where : str
        What the mapping is, for the message (``"model file m.json"``).
    aliases : mapping of str to str, optional
        Other names of known keys, suggested first (``{"mu_bar": "mu"}``).

    Raises
    ------
    ValueError
        One line: ``WHERE has unknown key 'K' (did you mean 'X'?); known keys: ...``, every unknown key
        named with its suggestion.

    Examples
    --------
    >>> check_keys({"mu_bar": 1.0}, ["F0", "mu"], where="model file m.json")
    Traceback (most recent call last):
    ...
    ValueError: model file m.json has unknown key 'mu_bar' (did you mean 'mu'?); known keys: F0, mu
    """
    known = list(known)
    allowed = set(known)
    unknown = [str(k) for k in mapping if k not in allowed]
    if not unknown:
        return
    parts = []
    for key in unknown:
        guess = closest_key(key, known, aliases=aliases)
        parts.append(f"{key!r}" + (f" (did you mean {guess!r}?)" if guess else ""))
    noun = "key" if len(unknown) == 1 else "keys"
    raise ValueError(f"{where} has unknown {noun} {', '.join(parts)}; known keys: {', '.join(sorted(known))}")
