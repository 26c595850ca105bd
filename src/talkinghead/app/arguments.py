"""Argument definitions of the commands whose options outgrew ``cli.py``: how ``build`` analyses
(audio–video sync, the lip prior, the frames' expressions) and everything ``say`` takes besides its
text (which fills :class:`~talkinghead.app.say.SayRequest`). Numbers are :class:`~talkinghead.app.numbers.Range`
types, refused when parsed; other values are checked where they are used (``app.library``,
``app.say``), so a bad one is an input error naming the choices."""

from __future__ import annotations

import argparse

from talkinghead.app import numbers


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


def add_say_options(p: argparse.ArgumentParser) -> None:
    """Add ``say``'s options (all but the text) to ``p``."""
    p.add_argument("-o", "--output", default="talkinghead.mp4", help="MP4 to write (default talkinghead.mp4)")
    p.add_argument(
        "--speaker", help="speaker database folder (from talkinghead build; default: the built-in speaker)"
    )
    p.add_argument(
        "--rebuild-default", action="store_true", help="render and analyse the built-in default speaker anew"
    )
    p.add_argument("--audio", help="drive the head with this recorded speech instead of the TTS")
    p.add_argument("--transcript", help="with --audio: what is said (else phones are recognised)")
    p.add_argument("--voice", default="joe", choices=["joe", "espeak"], help="TTS engine (default: joe)")
    p.add_argument(
        "--fps",
        type=numbers.FPS,
        help=numbers.FPS.help("output frame rate (default: the speaker's)"),
    )
    p.add_argument(
        "--timeline", help="write the selected database frame, costs and junctions per frame (JSON)"
    )
    p.add_argument("--cues", help="write mouth cues in Rhubarb Lip Sync's format (.json or .tsv)")
    p.add_argument("--junctions", default="morph", choices=["morph", "blend", "cut"],
                   help="junctions of selected segments with a large visual difference: morph them (default), "
                   "cross-dissolve them (blend, for comparison) or cut every junction")  # fmt: skip
    p.add_argument("--weights", help="unit-selection weights file (from talkinghead optimize) to use")
    p.add_argument("--debug-composite", metavar="DIR",
                   help="write per frame the background view, the selected and relit mouth, the light gain and "
                   "the pasting masks into this new folder (PNG, frames.jsonl)")  # fmt: skip
    p.add_argument("--no-shape-correction", action="store_true",
                   help="paste the selected mouths as recorded (by default nearly closed mouths are closed where "
                   "a p, b or m must show closed lips, and recorded speech's heard lip heights are followed a little)")  # fmt: skip
    p.add_argument("--head-motion", default="flexible", choices=["flexible", "repeated"],
                   help="flexible (default): the head moves in recorded head-motion patterns, chosen as the "
                   "<prosody motion> tags say and joined by morphs; repeated: one recorded background is played "
                   "forwards and backwards (also where the database has no speaking patterns)")  # fmt: skip
    p.add_argument("--transition-alpha", default="hermite", choices=["hermite", "sine", "linear"],
                   help="how the head-motion morphs advance: along the two patterns' speeds (hermite, default), "
                   "easing in and out (sine) or evenly (linear)")  # fmt: skip
    p.add_argument("--expression-window", type=numbers.EXPRESSION_WINDOW, default=1, metavar="WORDS",
                   help=numbers.EXPRESSION_WINDOW.help("how many words either side of a tagged change of "
                   "expression the mouths may switch in, where their images meet best (default 1; 0: exactly "
                   "at the tag)"))  # fmt: skip
