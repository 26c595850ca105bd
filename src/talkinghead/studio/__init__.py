"""Studio: the recording protocol and prompt corpus, the synthetic actor (the built-in default
speaker), a browser recording page and the conversion of its takes.

Import rule: ``studio`` imports ``cache``, ``markup``, ``speech``, ``vision``, ``models``, ``database``,
``analysis`` (it builds the default speaker) and ``export``, never ``synthesis``, ``evaluate``,
``optimize``, ``app`` or ``cli``.
"""
