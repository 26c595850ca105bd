"""Pareto optimisation of the unit-selection weights (thesis sec. 2.3.2, 2.4.2).

* :mod:`~talkinghead.optimize.space`: the searched weights (Eq. 2.6–2.7, optionally β1, β3, n, K)
  as genes;
* :mod:`~talkinghead.optimize.training`: the left-out training/test recordings, analysed once;
* :mod:`~talkinghead.optimize.objectives`: the FIDM objectives (Eq. 2.12–2.15) and the similarity
  with the real sequences (r_pca, r_h of Eq. 2.16, closure match of Eq. 5.1) of one set of weights;
* :mod:`~talkinghead.optimize.pareto`: NSGA-II (pymoo) with checkpoints, the front, the choice;
* :mod:`~talkinghead.optimize.weightsfile`: ``weights.json`` and ``--apply`` into ``speaker.json``;
* :mod:`~talkinghead.optimize.plots`: Fig. 2.16 a, b and Fig. 2.17;
* :mod:`~talkinghead.optimize.run`: :func:`optimize_speaker`, what ``talkinghead optimize`` calls.

Import rule: ``optimize`` imports ``speech``, ``vision``, ``models``, ``database``, ``analysis``,
``synthesis`` and ``evaluate`` (it runs the selection and scores it as evaluate does), never ``studio``,
``export``, ``app`` or ``cli``. Import the submodules themselves: nothing is imported here, so
reading the defaults in :mod:`~talkinghead.optimize.space` (the command line parser does) stays light.
"""
