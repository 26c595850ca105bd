"""Pairing two phone sequences by weighted edit distance (banded, so long inputs stay linear).

Substitutions are cheap within a viseme and dear across vowel/consonant, so the pairing follows
what the mouth does rather than exact phone identity.
"""

from __future__ import annotations

from collections.abc import Sequence

from talkinghead.speech.phones import VOWELS, viseme


def _substitution_cost(a: str, b: str) -> float:
    """Edit cost of pairing phone ``a`` with ``b``: cheap within a viseme, dear across vowel/consonant."""
    if a == b:
        return 0.0
    if viseme(a) == viseme(b):
        return 0.4
    if (a in VOWELS) == (b in VOWELS):
        return 0.8
    return 2.5


def align_sequences(hyp: Sequence[str], ref: Sequence[str], band: int = 40) -> list[int | None]:
    """For each ``hyp`` phone, the index of the ``ref`` phone it pairs with (None: inserted).

    Weighted edit distance (insertions and deletions cost 1, substitutions
    :func:`_substitution_cost`) computed within ``band + |len(hyp) − len(ref)|`` of the diagonal,
    so long inputs stay linear in time and memory.
    """
    n, m = len(hyp), len(ref)
    if n == 0:
        return []
    if m == 0:
        return [None] * n
    width = band + abs(n - m)
    inf = float("inf")
    bounds: list[tuple[int, int]] = []
    costs: list[list[float]] = []
    moves: list[list[int]] = []  # 0 diagonal, 1 insertion (hyp only), 2 deletion (ref only)
    for i in range(n + 1):
        centre = (i * m) // n
        lo, hi = max(0, centre - width), min(m, centre + width)
        row = [inf] * (hi - lo + 1)
        move = [0] * (hi - lo + 1)
        plo, phi = bounds[-1] if bounds else (0, -1)
        prev = costs[-1] if costs else []
        for j in range(lo, hi + 1):
            if i == 0:
                row[j - lo], move[j - lo] = float(j), 2
                continue
            best, how = inf, 0
            if plo <= j - 1 <= phi and j >= 1:
                best = prev[j - 1 - plo] + _substitution_cost(hyp[i - 1], ref[j - 1])
            if plo <= j <= phi and prev[j - plo] + 1.0 < best:
                best, how = prev[j - plo] + 1.0, 1
            if j > lo and row[j - 1 - lo] + 1.0 < best:
                best, how = row[j - 1 - lo] + 1.0, 2
            row[j - lo], move[j - lo] = best, how
        bounds.append((lo, hi))
        costs.append(row)
        moves.append(move)
    pairs: list[int | None] = [None] * n
    i, j = n, m
    while i > 0:
        lo, _ = bounds[i]
        how = moves[i][j - lo]
        if how == 0:
            pairs[i - 1] = j - 1
            i, j = i - 1, j - 1
        elif how == 1:
            i -= 1
        else:
            j -= 1
    return pairs
