"""The speaker database: one directory per recorded person (DESIGN.md, "Speaker database").

``store`` owns the on-disk format (versioned, written atomically, checked on every open) and the
build's resumable per-utterance cache; ``build`` runs the analysis pipeline that fills it;
``headmotion`` collects the head-motion patterns. This package reads ``speech`` and ``vision``
and never imports ``synthesis``.
"""
