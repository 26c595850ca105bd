"""Synthesis: from a phone track (and expression / motion spans) to the frames of an animation.

* :mod:`talkinghead.synthesis.costs` — the unit-selection costs: target cost (Eq. 2.1) over a phone
  context with the phone distance matrix ``M`` (Eq. 2.2), concatenation cost (Eq. 2.3) of the visual
  cost (Eq. 2.4) and the skip cost (Eq. 2.5), weighted by
  :class:`~talkinghead.models.weights.Weights`.
* :mod:`talkinghead.synthesis.viterbi` — a generic vectorised Viterbi search that also returns the
  path-cost terms C1, C2, C3 of Eq. 2.7.
* :mod:`talkinghead.synthesis.index` — the per-speaker precomputation of the selection,
  :class:`~talkinghead.synthesis.index.SelectionIndex` (context phones, features, candidate rows per
  viseme).
* :mod:`talkinghead.synthesis.targets` — the target-cost terms not in the thesis: the audio target of
  recorded speech and the bilabial closure.
* :mod:`talkinghead.synthesis.mouth` — the mouth unit selection (sec. 2.2.2, 3.3): candidates per
  frame from its viseme (Table 2.1), pruning, Viterbi, and the resulting
  :class:`~talkinghead.synthesis.mouth.Selection`.
* :mod:`talkinghead.synthesis.morph` — morphing at large junctions: both mouths warped to the
  interpolated AAM lip shape, then cross-dissolved (sec. 2.3.1, Fig. 2.13).
* :mod:`talkinghead.synthesis.composite` — how a mouth image is relit to meet its background (the
  light match) and which recordings are lit like it.
* :mod:`talkinghead.synthesis.render` — pose-correct pasting of the mouths onto background frames
  (sec. 2.2.1, Fig. 2.4).
* :mod:`talkinghead.synthesis.pipeline` — text or recorded speech → timed phones → selection → frames
  (what ``say`` runs).

Import rule: ``synthesis`` imports ``errors``, ``files``, ``markup``, ``speech``, ``vision``, ``models``,
``database`` and ``synthesis``; never ``analysis``, ``evaluate``, ``optimize``, ``studio``, ``export`` or
``cli`` (DESIGN.md, import rules).
"""
