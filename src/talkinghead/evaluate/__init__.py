"""Evaluation of synthesized talking-head sequences against real recordings (thesis ch. 5).

* :mod:`talkinghead.evaluate.objective`: objective lip-sync metrics on per-frame trajectories of a
  synthesized and a real sequence of the same utterance: closure match rate (Eq. 5.1), turning-point
  match and mismatch rates (Eq. 5.2–5.3), normalized cross-correlation r_h / r_pca (Eq. 2.16),
  closure timing offset and mouth-open rate during silence.
* :mod:`talkinghead.evaluate.compare`: the sec. 5.1 procedure: recordings left out of a speaker
  database analysed with its own models, unit selection driven by their real audio and alignment,
  scored against them together with two baselines.
* :mod:`talkinghead.evaluate.plots`: trajectory plots like Fig. 2.18 and Fig. 5.2 (the only module
  here that writes files).
"""
