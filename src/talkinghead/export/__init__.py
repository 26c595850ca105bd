"""Exporters: what other avatar tools read (Rhubarb Lip Sync mouth cues, timelines, video files) and
the compositing debug video.

Import rule: ``export`` imports ``speech``, ``database`` and ``synthesis`` (the values it writes out),
never ``analysis``, ``evaluate``, ``optimize``, ``studio``, ``app`` or ``cli``.
"""
