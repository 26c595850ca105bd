"""The ``talkinghead`` command: parses arguments, calls the application layer, prints. Nothing else.

Each command has a handler ``cmd_NAME``; the :mod:`talkinghead.app` module it runs is imported when
the command runs (:func:`app`), so ``talkinghead tts`` never loads the vision stack.

Every numeric option's ``type`` is a :class:`~talkinghead.app.numbers.Range` (one rule: finite, of its
kind, in the range ``--help`` shows), so a bad number is refused before any work.

Exit codes: 0 success, 2 bad input (the message names the input and what to do), 1 a bug; stopped by
a signal, 128 + its number (130 SIGINT, 143 SIGTERM, 129 SIGHUP); 141 when the reader of the output
went away (``| head``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import logging
import os
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from tqdm import tqdm

from talkinghead import __version__
from talkinghead.app import arguments, numbers, serve_arguments
from talkinghead.errors import InputError
from talkinghead.files import disk_error

log = logging.getLogger("talkinghead")
WORKERS = max(1, min(os.cpu_count() or 1, 4))
"""Default worker processes of ``build`` and ``optimize``."""


def app(name: str) -> ModuleType:
    """The application module ``talkinghead.app.NAME`` (imported on first use)."""
    return importlib.import_module(f"talkinghead.app.{name}")


def _mouth_size(value: str) -> tuple[int, int]:
    """``WxH``, each side a number of :data:`~talkinghead.app.numbers.MOUTH_SIDE`."""
    try:
        w, h = (numbers.MOUTH_SIDE.parse(v) for v in value.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"{value!r} is not WxH with width and height from {numbers.MOUTH_SIDE.text()}, e.g. 128x96 ({exc})"
        ) from None
    return int(w), int(h)


def _err(line: str) -> None:
    print(line, file=sys.stderr)


# -- commands ------------------------------------------------------------------------------------


def cmd_tts(args: argparse.Namespace) -> int:
    source = app("options").read_text(args.text, args.text_file)
    timing = Path(args.timing) if args.timing else None
    speech = app("speech").tts_to_files(
        source, Path(args.output), voice=args.voice, timing=timing, fps=args.fps
    )
    _err(f"{args.output}: {speech.audio.duration:.2f} s, {len(speech.timing.words)} words, "
         f"{len(speech.timing.phone_labels(spoken_only=True))} phones ({speech.engine})")  # fmt: skip
    return 0


def cmd_align(args: argparse.Namespace) -> int:
    transcript = (
        None if args.no_transcript else app("options").read_text(args.text, args.text_file, "transcript")
    )
    output = Path(args.output) if args.output else None
    result = app("speech").align_media(
        Path(args.media), transcript, fmt=args.format, fps=args.fps, output=output
    )
    if output is None:
        sys.stdout.write(result.text)
    else:
        words, phones = len(result.timing.words), len(result.timing.phone_labels(spoken_only=True))
        _err(f"{args.output}: {words} words, {phones} phones")
    return 0


def cmd_build(args: argparse.Namespace) -> int:
    library = app("library")
    prior = None if args.no_lip_prior else args.lip_prior
    report = library.build(args.recordings, args.output, mouth_size=args.mouth_size, av_sync=not args.no_av_sync,
                           workers=args.workers, resume=args.resume, progress=True, lip_prior=prior,
                           expressions=args.expressions)  # fmt: skip
    _err(f"{report.path}: {report.utterances} utterances, {report.frames} frames in {report.seconds:.0f} s "
         f"({report.frames_per_second:.1f} frames/s; {report.reused} utterances reused)")  # fmt: skip
    for w in report.warnings:
        _err(f"  warning: {w}")
    if report.skipped:
        _err(f"skipped {len(report.skipped)} recordings:")
        for s in report.skipped:
            _err(f"  {s.utterance} ({s.source}): {s.reason}")
    for line in _capability_lines(app("capability").write_report(report.path)):
        _err(line)
    return 0


def _capability_lines(cap: dict[str, Any] | None) -> list[str]:
    """What a database can do, as ``build`` and ``info`` print it."""
    if not cap:
        return []
    out = []
    h = cap.get("held_out")
    if h:
        out.append(f"  its own sentences, each held out ({h['sentences']}), as rendered: closure match {h['closure_match_rate']:.3f}, "
                   f"r_h {h['r_h']:.3f}, r_pca {h['r_pca']:.3f}, mean segment {h['mean_segment_frames']:.1f} frames")  # fmt: skip
    gaps = [*cap["visemes_missing"], *(f"{v} ({n} frames)" for v, n in cap["visemes_thin"].items())]
    if gaps:
        out.append("  visemes missing or thin: " + ", ".join(gaps))
    out.append(
        f"  viseme pairs of English covered: {cap['viseme_pairs_covered']} of {cap['viseme_pairs_in_english']}"
    )
    if cap["record_next"]:
        out.append("  to fill the gaps, record next:")
        out += [f"    {i}. {s}" for i, s in enumerate(cap["record_next"], 1)]
    return out


def cmd_info(args: argparse.Namespace) -> int:
    report = app("library").check(args.speaker) if args.check else None
    if report is not None:
        print(json.dumps(report.as_dict(), indent=1) if args.json else "\n".join(report.lines()))
        if not report.ok:
            raise InputError(report.verdict())
    data = app("library").speaker_info(args.speaker)
    if report is not None and not args.json:
        print(report.verdict())
    if args.json:
        print(json.dumps(data, indent=1, default=str))
        return 0
    print(f"{data['path']}  (format {data['format_version']})")
    print(f"  {data['utterances']} utterances, {data['frames']} frames ({data['valid_frames']} with a face), "
          f"{data['fps']:g} fps")  # fmt: skip
    auto = (data.get("expression_detector") or {}).get("detected") or {}
    print(f"  mouth images {data['mouth_size'][0]}x{data['mouth_size'][1]}; frames per expression {data['expressions']}"
          + (f" ({len(auto)} utterances labelled by the smile detector)" if auto else ""))  # fmt: skip
    ev = data.get("pca_explained_variance") or []
    if ev:
        print(f"  PCA: {len(ev)} components, first 12 explain {100 * sum(ev[:12]):.1f} %")
    print("  frames per phone: " + ", ".join(f"{p} {n}" for p, n in data["phones"].items()))
    print("  frames per viseme: " + ", ".join(f"{v}: {n}" for v, n in data["visemes"].items()))
    if data["missing_phones"]:
        print(f"  missing phones: {' '.join(data['missing_phones'])}")
    if data["av_offsets"]:
        shown = ", ".join(f"{u} {1000 * s:+.0f} ms" for u, s in data["av_offsets"].items())
        print(f"  audio–video offsets corrected (sound after the mouth +): {shown}")
    print("  audio lip model: " + _lip_model_line(data["audio_lip_model"]))
    moves = data.get("head_motion_patterns") or {}
    scenes = data.get("head_motion_scenes") or 0
    print("  head-motion patterns: " + (", ".join(f"{t} {p['count']} ({p['seconds']:.1f} s)" for t, p in moves.items())
          or "none (the head replays one recording)") + (f"; in {scenes} scenes (a text moves in one)" if scenes > 1 else ""))  # fmt: skip
    if moves and not data.get("eyes_stored", True):
        print("  joins between patterns: on any frames (built before the eyes' openness was stored; rebuild so that "
              "joins begin and end on open eyes)")  # fmt: skip
    for line in _capability_lines(data.get("capability")):
        print(line)
    return 0


def _lip_model_line(lips: dict | None) -> str:
    if lips is None:
        return "none (recorded speech drives the selection by its phones only)"
    heard, sound = lips.get("held_out_r"), lips.get("sound_only_held_out_r")
    parts = [] if heard is None else [f"{lips.get('kind')}, from sound and phones {heard}"]
    if sound is not None:
        parts.append(f"{lips.get('sound_only_kind')}, from the sound alone {sound}")
    return "held-out r with the measured outer lip height: " + "; ".join(parts)


def cmd_say(args: argparse.Namespace) -> int:
    say = app("say")
    text = None if args.audio else app("options").read_text(args.text, args.text_file)
    if args.audio and (args.text is not None or args.text_file):
        raise InputError("give either TEXT (spoken by the TTS) or --audio with --transcript, not both")
    request = say.SayRequest(
        text=text, audio=Path(args.audio) if args.audio else None, transcript=args.transcript,
        speaker=Path(args.speaker) if args.speaker else None, rebuild_default=args.rebuild_default,
        voice=args.voice, fps=args.fps, weights=app("options").weights_file(args.weights), junctions=args.junctions,
        shape_corrected=not args.no_shape_correction, head_motion=args.head_motion, schedule=args.transition_alpha,
        expression_window=args.expression_window,
    )  # fmt: skip
    files = say.SayFiles(
        *(Path(p) if p else None for p in (args.output, args.timeline, args.cues, args.debug_composite))
    )
    say.check_say(request, files)
    with tqdm(desc="say", unit="word", disable=text is None, leave=False) as words:
        result = say.say_to_files(request, files, progress=_progress_to(words), notify=_err)
    _err(f"{result.video}: {result.frames} frames at {result.fps:g} fps, {result.duration:.2f} s, "
         f"mean segment {result.mean_segment:.1f} frames")  # fmt: skip
    return 0


def _progress_to(bar: Any) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that drives the tqdm ``bar``."""

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return update


def cmd_plot_motion(args: argparse.Namespace) -> int:
    text = app("options").read_text(args.text, args.text_file)
    r = app("motion").plot_motion(text, Path(args.output), speaker=Path(args.speaker) if args.speaker else None,
                                  voice=args.voice, notify=_err)  # fmt: skip
    _err(f"{r.folder}: {', '.join(f.name for f in r.files)}; {len(r.series.plans)} plans, {r.series.frames} frames, "
         f"{len(r.series.windows)} windows, {len(r.series.joins)} transitions")  # fmt: skip
    return 0


def cmd_report_expressions(args: argparse.Namespace) -> int:
    r = app("expressions").report_expressions(Path(args.output), speaker=Path(args.speaker) if args.speaker else None,
                                              threshold=args.threshold, notify=_err)  # fmt: skip
    s = r.numbers["switchable"]
    _err(f"{r.folder}: {', '.join(f.name for f in r.files)}; threshold {r.numbers['threshold']:.4g}; switchable "
         f"neutral→smile {s['neutral_to_smile']['share']:.0%}, smile→neutral {s['smile_to_neutral']['share']:.0%}")  # fmt: skip
    return 0


EVALUATE_KEYS = ("closure_match_rate", "closure_match_rate_bilabial", "closure_offset_mean", "r_tp", "f_tp",
                 "r_h", "r_pca", "silence_open_rate_synth")  # fmt: skip


def cmd_evaluate(args: argparse.Namespace) -> int:
    weights = app("options").weights_file(args.weights)  # a bad weights file is refused before any work
    report = app("evaluation").evaluate_speaker(
        args.speaker, args.recordings, weights=weights, plots=Path(args.plots) if args.plots else None,
        composite=not args.no_composite, progress=lambda name: _err(f"evaluating {name}"),
        shape_corrected=not args.no_shape_correction,
    )  # fmt: skip
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    print(f"{report['recordings']} recordings against {report['speaker']}")
    width = max(map(len, EVALUATE_KEYS)) + 2
    print(f"{'method':18s}" + "".join(f"{k:>{width}s}" for k in EVALUATE_KEYS))
    for m, row in report["summary"].items():
        print(f"{m:18s}" + "".join(f"{row.get(k) if row.get(k) is None else round(row[k], 3):>{width}}"
                                   for k in EVALUATE_KEYS))  # fmt: skip
    look = report["composite"]
    if look is not None:
        print("rendered look (seam excess ΔE, flicker ΔE, sharpness): "
              + ", ".join(f"{k} {look['synthesized'][k]} against {look['real'][k]} ({look['ratio'][k]}×)"
                          for k in look["ratio"]))  # fmt: skip
    for s in report["skipped"]:
        _err(f"skipped: {s}")
    return 0


def cmd_optimize(args: argparse.Namespace) -> int:
    def generation(r: Any) -> None:
        _err(f"generation {r.generation}/{r.generations}: {r.evaluations} evaluations, front {r.front} points, "
             f"best similarity {r.best_similarity:.3f}, {r.evaluations_per_second:.2f} evaluations/s")  # fmt: skip

    report = app("evaluation").optimize(
        args.speaker, args.train, args.output, test=args.test or (), plots=args.plots,
        search=[s for s in args.search.split(",") if s.strip()], population=args.population,
        generations=args.generations, database=args.database_sentences, workers=args.workers, seed=args.seed,
        apply=args.apply, resume=args.resume, progress=_err, generation_progress=generation,
    )  # fmt: skip
    c, b = report["chosen"], report["before"]
    _err(f"{args.output}: {report['run']['evaluations']} evaluations in {report['run']['seconds']:.0f} s, "
         f"front {len(report['front'])} points")  # fmt: skip
    print("weights: " + ", ".join(f"{k}={v:.4g}" for k, v in c["weights"].items()))
    rows = [("training chosen", c), ("training before", b)]
    rows += [(f"test {k}", report["test"][k]) for k in ("chosen", "before") if "test" in report]
    for name, row in rows:
        print(f"{name:16s} " + "  ".join(
            f"{k} {row[k]:.3f}" if row.get(k) is not None else f"{k} -"
            for k in ("r_pca", "r_h", "closure_match_rate", "r_tp", "tc_avg", "sl_avg", "vc_avg")
        ))  # fmt: skip
    if args.apply:
        _err(f"applied to {report['applied']}")
    return 0


def cmd_studio_plan(args: argparse.Namespace) -> int:
    s = app("recording").plan_session(args.output, args.sentences, conversation=not args.no_conversation)
    cov = s.coverage
    _err(f"{s.path}: {s.takes} takes ({s.sentences} sentences × 3 expressions"
         f"{'' if args.no_conversation else ' + conversation'}), {s.minutes:.0f} min of recording; "
         f"phones {cov['phones_covered']}/{cov['phones_in_english']}, "
         f"viseme pairs {cov['viseme_pairs_covered']}/{cov['viseme_pairs_in_english']}")  # fmt: skip
    return 0


def cmd_studio_coverage(args: argparse.Namespace) -> int:
    recording = app("recording")
    cov = recording.session_coverage(args.plan)
    sys.stdout.write(
        json.dumps(cov.to_dict(), indent=1) + "\n" if args.json else recording.coverage_text(cov)
    )
    return 0


def cmd_studio_record(args: argparse.Namespace) -> int:
    app("recording").record(args.plan, args.output, host=args.host, port=args.port,
                            open_browser=not args.no_browser, log=_err)  # fmt: skip
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    importlib.import_module("talkinghead.server.run").serve(args, notify=_err)  # loads the web stack
    return 0


# -- parser --------------------------------------------------------------------------------------


def _text_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("text", nargs="?", help="text with optional tags, or - for standard input")
    p.add_argument("--text-file", help="read the text from this UTF-8 file")


def _speech_parsers(sub: Any) -> None:
    p = sub.add_parser("tts", help="speak text (with tags) to an audio file, with its phone timing")
    _text_args(p)
    p.add_argument("-o", "--output", required=True,
                   help="audio file to write: .wav, or .mp3, .flac, .m4a, .ogg, .opus (encoded)")  # fmt: skip
    p.add_argument("--voice", default="joe", choices=["joe", "espeak"], help="TTS engine (default: joe)")
    p.add_argument("--timing", help="also write words and phones with their times as JSON")
    p.add_argument("--fps", type=numbers.FPS,
                   help=numbers.FPS.help("with --timing: add the phone of every video frame"))  # fmt: skip
    p.set_defaults(func=cmd_tts)
    p = sub.add_parser("align", help="time the words and phones of recorded speech (forced alignment)")
    p.add_argument("media", help="audio or video file (any container PyAV reads)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--text", help="the transcript")
    g.add_argument("--text-file", help="read the transcript from this UTF-8 file")
    g.add_argument("--no-transcript", action="store_true", help="recognise phones without a transcript")
    p.add_argument("--format", default="json", choices=["json", "textgrid", "tsv"], help="output format")
    p.add_argument("-o", "--output", help="file to write (default: standard output)")
    p.add_argument("--fps", type=numbers.FPS,
                   help=numbers.FPS.help("JSON: add the phone of every video frame at this rate"))  # fmt: skip
    p.set_defaults(func=cmd_align)


def _database_parsers(sub: Any) -> None:
    p = sub.add_parser("build", help="analyse recordings into a speaker database")
    p.add_argument(
        "recordings", nargs="+", help="folders of videos (with sidecar transcripts) or .jsonl manifests"
    )
    p.add_argument("-o", "--output", required=True, help="speaker database folder to write")
    p.add_argument("--workers", type=numbers.WORKERS, default=WORKERS, help=numbers.WORKERS.help(f"default {WORKERS}"))  # fmt: skip
    p.add_argument("--resume", action="store_true", help="reuse what an interrupted build finished")
    p.add_argument("--mouth-size", type=_mouth_size, default=(128, 96),
                   help=f"normalized mouth image WxH (each from {numbers.MOUTH_SIDE.text()})")  # fmt: skip
    arguments.add_build_analysis(p)
    p.set_defaults(func=cmd_build)
    p = sub.add_parser("info", help="describe a speaker database")
    p.add_argument("speaker", help="speaker database folder")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument(
        "--check", action="store_true", help="first read every file whole and list what is damaged (exit 2)"
    )
    p.set_defaults(func=cmd_info)


def _say_parser(sub: Any) -> None:
    p = sub.add_parser("say", help="make the talking head say a text (or lip-sync recorded speech)")
    _text_args(p)
    arguments.add_say_options(p)
    p.set_defaults(func=cmd_say)
    p = sub.add_parser("plot-motion", help="plot the head motion say plans for a text (Fig. 4.10, 4.13)")
    _text_args(p)
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="new or empty folder for the plots")
    p.add_argument("--speaker", help="speaker database folder (default: the built-in speaker)")
    p.add_argument("--voice", default="joe", choices=["joe", "espeak"], help="TTS engine (default: joe)")
    p.set_defaults(func=cmd_plot_motion)
    p = sub.add_parser("report-expressions", help="neutral against smiling mouths of a database (Fig. 3.4–3.8)")  # fmt: skip
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="new or empty folder for the report")
    p.add_argument("--speaker", help="speaker database folder (default: the built-in speaker)")
    p.add_argument("--threshold", type=numbers.SWITCH_THRESHOLD, help=numbers.SWITCH_THRESHOLD.help(
                   "switching distance of Eq. 3.1 (default: the database's)"))  # fmt: skip
    p.set_defaults(func=cmd_report_expressions)


def _evaluate_parser(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="objective lip-sync scores against real recordings (sec. 5.1)")
    p.add_argument("--speaker", required=True, help="speaker database folder")
    p.add_argument("recordings", nargs="+", help="recordings left out of the database (folders or manifests)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.add_argument("--plots", help="write trajectory plots (Fig. 2.18, 5.2) into this folder")
    p.add_argument("--weights", help="unit-selection weights file (from talkinghead optimize) to use")
    p.add_argument("--no-composite", action="store_true",
                   help="score the lip sync only: do not render the selections and measure their seams and sharpness")  # fmt: skip
    p.add_argument("--no-shape-correction", action="store_true",
                   help="score the mouths as selected, without the shape correction say applies")  # fmt: skip
    p.set_defaults(func=cmd_evaluate)


def _optimize_parser(sub: Any) -> None:
    space = importlib.import_module("talkinghead.optimize.space")  # its defaults are the options' defaults
    p = sub.add_parser("optimize", help="Pareto-optimise the unit-selection weights (sec. 2.3.2)")
    p.add_argument("--speaker", required=True, help="speaker database folder")
    p.add_argument("--train", nargs="+", default=[],
                   help="training recordings left out of the database (without them: only held-out database sentences)")  # fmt: skip
    p.add_argument("--test", nargs="+", help="test recordings: report chosen vs current weights on them")
    p.add_argument("-o", "--output", required=True, help="weights file to write (JSON)")
    p.add_argument("--plots", help="write Fig. 2.16 a, b and Fig. 2.17 into this folder")
    p.add_argument("--generations", type=numbers.GENERATIONS, default=space.DEFAULT_GENERATIONS,
                   help=numbers.GENERATIONS.help("NSGA-II generations"))  # fmt: skip
    p.add_argument("--population", type=numbers.POPULATION, default=space.DEFAULT_POPULATION,
                   help=numbers.POPULATION.help("individuals per generation"))  # fmt: skip
    p.add_argument("--search", default=",".join(space.WEIGHTS_ONLY),
                   help=f"comma-separated parameters to search, of {','.join(space.PARAMETERS)} (default: the 4 weights)")  # fmt: skip
    p.add_argument("--database-sentences", type=numbers.DATABASE_SENTENCES,
                   default=space.DEFAULT_DATABASE_SENTENCES, help=numbers.DATABASE_SENTENCES.help(
                   "database sentences added to the training set, each left out of the database while it "
                   f"is selected for (leave-one-out; default {space.DEFAULT_DATABASE_SENTENCES}, 0: only --train)"))  # fmt: skip
    p.add_argument("--seed", type=numbers.SEED, default=1,
                   help=numbers.SEED.help("random seed of the genetic algorithm"))  # fmt: skip
    p.add_argument(
        "--workers",
        type=numbers.WORKERS,
        default=WORKERS,
        help=numbers.WORKERS.help(f"default {WORKERS}"),
    )
    p.add_argument("--apply", action="store_true", help="also write the weights into the speaker.json")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    p.set_defaults(func=cmd_optimize)


def _studio_parser(sub: Any) -> None:
    p = sub.add_parser("studio", help="record your own speaker: prompt corpus, session plan, recording page")
    studio = p.add_subparsers(dest="studio_command", required=True, metavar="STUDIO_COMMAND")
    q = studio.add_parser("plan", help="write a recording session (the thesis' protocol) as a manifest")
    q.add_argument("-n", "--sentences", type=numbers.PLAN_SENTENCES,
                   help=numbers.PLAN_SENTENCES.help("sentences, chosen for coverage (default 150)"))  # fmt: skip
    q.add_argument("-o", "--output", required=True, help="the plan, a .jsonl manifest")
    q.add_argument("--no-conversation", action="store_true", help="leave out the conversation part")
    q.set_defaults(func=cmd_studio_plan)
    q = studio.add_parser("coverage", help="phones and viseme pairs covered by the corpus or a plan")
    q.add_argument("--plan", help="a plan written by 'studio plan' (default: the whole corpus)")
    q.add_argument("--json", action="store_true", help="print JSON")
    q.set_defaults(func=cmd_studio_coverage)
    q = studio.add_parser("record", help="serve the browser page that records a plan's takes")
    q.add_argument("plan", help="a plan written by 'studio plan'")
    q.add_argument("-o", "--output", required=True, help="session folder (new, empty, or this plan's)")
    q.add_argument("--port", type=numbers.PORT, default=8765, help=numbers.PORT.help("port to serve on"))
    q.add_argument("--host", default="127.0.0.1", help="address to serve on (the camera needs localhost)")
    q.add_argument("--no-browser", action="store_true", help="do not open a browser")
    q.set_defaults(func=cmd_studio_record)
    p = sub.add_parser("serve", help="serve the speakers over HTTP: video or timeline of a text (REST, /docs)")
    serve_arguments.add_serve_options(p)
    p.set_defaults(func=cmd_serve)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="talkinghead", description="A photo-realistic, expressive talking head driven by text or speech."
    )
    parser.add_argument("--version", action="version", version=f"talkinghead {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_speech_parsers, _database_parsers, _say_parser, _evaluate_parser, _optimize_parser, _studio_parser):  # fmt: skip
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. A signal (SIGINT, SIGTERM, SIGHUP) ends it cleanly (its temporary files
    removed, its workers stopped) with exit code 128 + the signal's number; a closed standard output
    (``| head``) ends it quietly with 141."""
    try:
        return _run(build_parser().parse_args(argv))
    except BrokenPipeError as exc:
        streams = app("streams")
        if not streams.reader_gone(exc):
            raise
        return streams.quiet_exit()


OUTPUTS: dict[str, tuple[tuple[str, str], ...]] = {
    "tts": (("-o", "output"), ("--timing", "timing")),
    "align": (("-o", "output"),),
    "build": (("-o", "output"),),
    "say": (
        ("-o", "output"),
        ("--timeline", "timeline"),
        ("--cues", "cues"),
        ("--debug-composite", "debug_composite"),
    ),
    "plot-motion": (("-o", "output"),),
    "report-expressions": (("-o", "output"),),
    "evaluate": (("--plots", "plots"),),
    "optimize": (("-o", "output"), ("--plots", "plots")),
    "studio plan": (("-o", "output"),),
    "studio record": (("-o", "output"),),
}
"""Per command, ``(label, argument)`` of every path it writes (checked by :func:`_check_paths`)."""
INPUTS: dict[str, tuple[tuple[str, str], ...]] = {
    "tts": (("--text-file", "text_file"),),
    "align": (("", "media"), ("--text-file", "text_file")),
    "build": (("", "recordings"),),
    "say": (
        ("--text-file", "text_file"),
        ("--audio", "audio"),
        ("--speaker", "speaker"),
        ("--weights", "weights"),
    ),
    "plot-motion": (("--text-file", "text_file"), ("--speaker", "speaker")),
    "report-expressions": (("--speaker", "speaker"),),
    "evaluate": (("--speaker", "speaker"), ("", "recordings"), ("--weights", "weights")),
    "optimize": (("--speaker", "speaker"), ("--train", "train"), ("--test", "test")),
    "studio record": (("", "plan"),),
}
"""Per command, ``(label, argument)`` of every path it reads."""
REPLACED = {"build": ("-o",)}
"""The outputs a command replaces whole (no input may lie inside them)."""


def _check_paths(args: argparse.Namespace) -> None:
    """Refuse outputs that coincide with each other or an input, or lie in a speaker database
    (:mod:`talkinghead.app.outputs`), before the command does anything."""
    command = f"{args.command} {args.studio_command}" if args.command == "studio" else args.command

    def given(table: dict[str, tuple[tuple[str, str], ...]]) -> list[tuple[str, Any]]:
        out: list[tuple[str, Any]] = []
        for label, name in table.get(command, ()):
            value = getattr(args, name, None)
            out += [(label, v) for v in value] if isinstance(value, list) else [(label, value)]
        return out

    app("outputs").check_paths(given(OUTPUTS), given(INPUTS), replaced=REPLACED.get(command, ()))


def _run(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )
    interrupts = app("interrupts")
    try:
        with interrupts.signal_guard():
            _check_paths(args)
            return args.func(args)
    except InputError as exc:
        print(f"talkinghead {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a write the disk refused where no path was at hand to name
        refusal = disk_error(exc, "a file being written")
        if refusal is None:
            raise
        print(f"talkinghead {args.command}: error: {refusal}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        stopped = exc if isinstance(exc, interrupts.Interrupted) else interrupts.Interrupted(signal.SIGINT)
        interrupts.quiet_finalisers()
        with contextlib.suppress(OSError):  # after SIGHUP the terminal may be gone
            print(f"talkinghead {args.command}: interrupted ({stopped.name})", file=sys.stderr)
        return stopped.exit_code


if __name__ == "__main__":
    sys.exit(main())
