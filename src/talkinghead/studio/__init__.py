"""Studio: the recording protocol and prompt corpus, the synthetic actor, a browser recording page."""
