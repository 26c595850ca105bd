"""The analysis: recordings → speaker database (thesis sec. 2.2.1, 2.3.1), stage by stage.

:mod:`.build` runs the stages (:mod:`.track`, :mod:`.normalize`, :mod:`.lips`, :mod:`.write`) with
one stage runner (:mod:`.stages`: the work-folder cache, the process pool, the progress bars) over
the recordings :mod:`.recordings` finds; :mod:`.recording` analyses a recording with an existing
database's models for evaluation and optimisation.

Import rule: ``analysis`` imports ``errors``, ``files``, ``series``, ``speech``, ``vision``,
``models`` and ``database`` (which it fills), never ``synthesis``, ``evaluate``, ``optimize``,
``studio``, ``export``, ``app`` or ``cli``.
"""
