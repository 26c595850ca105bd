"""Where talkinghead keeps what it makes once and reuses: the built-in default speaker
(:mod:`talkinghead.studio.default`) and the optimised voice graph (:mod:`talkinghead.speech.voice`).

``$TALKINGHEAD_CACHE`` if set, else the user cache folder (``platformdirs``, e.g.
``~/.cache/talkinghead``).
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

ENV_CACHE = "TALKINGHEAD_CACHE"


def cache_root(cache: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``cache``, else ``$TALKINGHEAD_CACHE``, else the user cache."""
    if cache is not None:
        return Path(cache)
    env = os.environ.get(ENV_CACHE)
    if env:
        return Path(env)

    return Path(platformdirs.user_cache_dir("talkinghead"))
