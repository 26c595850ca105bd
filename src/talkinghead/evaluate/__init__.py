"""Evaluation of synthesized talking-head sequences against real recordings (thesis ch. 5).

Objective lip-sync metrics on per-frame trajectories of a synthesized and a real sequence of the same
utterance (sec. 5.1):

* :mod:`talkinghead.evaluate.trajectories`: the per-frame trajectories of one sequence, the timing
  tolerance and the handling of invalid frames.
* :mod:`talkinghead.evaluate.events`: closures (Eq. 5.1) and turning points (Eq. 5.2–5.3) of one
  trajectory.
* :mod:`talkinghead.evaluate.matching`: one-to-one matching of synthesized to real events, closure
  match rate (Eq. 5.1), turning-point match and mismatch rates (Eq. 5.2–5.3), closure timing offset.
* :mod:`talkinghead.evaluate.correlation`: normalized cross-correlation r_h / r_pca (Eq. 2.16).
* :mod:`talkinghead.evaluate.silence`: mouth-open rate during silence, the speaking part.
* :mod:`talkinghead.evaluate.objective`: all of them for one utterance
  (:class:`~talkinghead.evaluate.objective.ObjectiveScores`) and their summary over utterances.

And:

* :mod:`talkinghead.evaluate.compare`: the sec. 5.1 procedure: recordings left out of a speaker
  database analysed with its own models, unit selection driven by their real audio and alignment,
  scored against them together with two baselines.
* :mod:`talkinghead.evaluate.composite`: the look of a rendered video from its frames alone.
* :mod:`talkinghead.evaluate.plots`: trajectory plots like Fig. 2.18 and Fig. 5.2.
* :mod:`talkinghead.evaluate.motion_plots`: a text's planned head motion like Fig. 4.10, 4.13–4.14
  and 4.16 (with :mod:`~talkinghead.evaluate.plots` the only modules here that write files).

Import rule: ``evaluate`` imports everything below it (``errors``, ``files``, ``speech``, ``vision``,
``models``, ``database``, ``analysis``, ``synthesis``), never ``optimize``, ``studio``, ``export`` or
``cli``.
"""
