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

from ._validation import as_matrix, as_positive_scalar, as_vertex_stack

__all__ = ["as_matrix", "as_positive_scalar", "as_vertex_stack"]
