"""Speech front end: phone set, text normalisation, TTS, forced alignment.

Import rule: speech imports only :mod:`talkinghead.errors`, :mod:`~talkinghead.files`,
:mod:`~talkinghead.cache`, :mod:`~talkinghead.markup` and its own modules, never vision, database,
analysis, synthesis, evaluate, optimize, studio, export or cli: the later stages build on speech,
so speech must not depend on them. The entry points for speaking are in :mod:`talkinghead.speech.tts`.
"""
