"""The speaker database: one directory per recorded person (DESIGN.md, "Speaker database").

:mod:`.layout` names its files and tables, :mod:`.meta` is ``speaker.json`` (typed, one reader, one
writer), :mod:`.writer` stores a new database atomically, :mod:`.store` opens one for reading
(:mod:`.frames`, :mod:`.chunks`), :mod:`.info` summarises it. The database only stores and reads:
what goes in is computed by :mod:`talkinghead.analysis`.

Import rule: ``database`` imports ``errors``, ``files``, ``speech``, ``vision`` and ``models`` (the
types it stores), never ``analysis`` or anything above it.
"""
