"""Synthesis: from a phone track (and expression / motion spans) to the frames of an animation.

* :mod:`talkinghead.synthesis.costs` — the unit-selection costs: target cost (Eq. 2.1) over a phone
  context with the phone distance matrix ``M`` (Eq. 2.2), concatenation cost (Eq. 2.3) of the visual
  cost (Eq. 2.4) and the skip cost (Eq. 2.5), and their :class:`~talkinghead.synthesis.costs.Weights`.
* :mod:`talkinghead.synthesis.viterbi` — a generic vectorised Viterbi search that also returns the
  path-cost terms C1, C2, C3 of Eq. 2.7.
* :mod:`talkinghead.synthesis.mouth` — the mouth unit selection (sec. 2.2.2, 3.3): candidates per
  frame from its viseme (Table 2.1), pruning, Viterbi, and the resulting
  :class:`~talkinghead.synthesis.mouth.Selection`.

Synthesis reads ``database``, ``speech`` and ``markup``; it never imports ``evaluate``, ``optimize``
or ``studio`` (DESIGN.md, import rules).
"""
