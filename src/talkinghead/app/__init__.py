"""The application layer: what the commands do, as functions the command line and the web server
call alike (``say_to_files``, ``build``, ``evaluate``, …). Each takes plain values and paths, checks
every input before any work, writes its outputs atomically and returns a small result to report;
none of them prints.

Import rule: ``app`` may import every package of the library (never ``cli``); nothing in the library
imports ``app``.
"""
