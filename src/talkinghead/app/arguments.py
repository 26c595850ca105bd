"""Argument definitions of the commands whose options outgrew ``cli.py``: how ``build`` analyses
(audio–video sync, the lip prior, the frames' expressions). Parsing only: every value is checked
where it is used (``app.library``), so a bad one is an input error naming the choices."""

from __future__ import annotations

import argparse


def add_build_analysis(p: argparse.ArgumentParser) -> None:
    """``build``'s options of the analysis itself."""
    p.add_argument("--no-av-sync", action="store_true",
                   help="keep every recording's audio timing as it is (by default a clear audio–video offset, "
                   "found from the lips and the loudness, is corrected and reported)")  # fmt: skip
    p.add_argument("--lip-prior", default="package", metavar="PATH",
                   help="speaker-independent lip model the audio lip models may adapt (default: the one "
                   "shipped with the package; benchmarks/lip_prior.py --write makes others)")  # fmt: skip
    p.add_argument(
        "--no-lip-prior", action="store_true", help="fit the audio lip models on the speaker alone"
    )
    p.add_argument("--expressions", default="auto", metavar="MODE",
                   help="every frame's expression: auto (default) the manifest's label, and where a recording "
                   "has none the smile detector's; manifest the manifest's label, neutral where none; "
                   "neutral every frame neutral")  # fmt: skip
