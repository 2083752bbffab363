"""Within-subject block orders: a balanced Latin square (Williams design) over the conditions.

``order_rows(n)`` lists the condition orders participants are balanced over, as tuples of
condition positions (0..n-1, the study's order of conditions):

- n even: the n rows of Williams' balanced Latin square. Row 0 is 0, 1, n-1, 2, n-2, ...; row i
  adds i to every entry (mod n). Every condition stands in every position once, and every
  condition directly follows every other condition exactly once (first-order carry-over balance).
- n odd: no n-row square balances carry-over, so the design has 2n rows: those n rows and each of
  them reversed. Every condition is in every position twice and follows every other one twice.
- n = 1: the one order (a within-subjects study needs at least two conditions; see the study file).

Participants take the row with the fewest completed and recently active participants, with the
same rule and lock as between-subjects conditions (``app.participant.assignment``), so the rows
stay filled equally as participants arrive at once; with a multiple of the row count, every
condition is in every position equally often.
"""

from __future__ import annotations

from functools import cache

__all__ = ["order_rows"]


@cache
def order_rows(n: int) -> tuple[tuple[int, ...], ...]:
    """The counterbalancing rows for ``n`` conditions (see the module docstring)."""
    if n < 1:
        raise ValueError(f"order_rows needs at least one condition, got {n}")
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    square = tuple(tuple((c + i) % n for c in first) for i in range(n))
    if n % 2 == 1 and n > 1:
        return square + tuple(tuple(reversed(row)) for row in square)
    return square
