"""The ``talkinghead`` command: parses arguments, calls the library, prints. Nothing else.

Exit codes: 0 success, 2 bad input (the message names the input and what to do), 1 a bug.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from talkinghead import __version__
from talkinghead.errors import InputError

log = logging.getLogger("talkinghead")


# -- helpers -------------------------------------------------------------------------------------


def _read_text_arg(text: str | None, text_file: str | None, what: str = "text") -> str:
    """The text given inline, from a file, or from stdin (``-``)."""
    if text_file is not None:
        p = Path(text_file)
        if not p.is_file():
            raise InputError(f"{p}: no such text file; check the path")
        try:
            return p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{p}: is not UTF-8 text ({exc}); save it as UTF-8") from exc
    if text == "-":
        return sys.stdin.read()
    if text is None:
        raise InputError(f"no {what} given; pass it as an argument or with --text-file")
    return text


def _positive(kind: type) -> Callable[[str], float]:
    def parse(value: str):
        try:
            v = kind(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{value!r} is not a number") from None
        if v <= 0:
            raise argparse.ArgumentTypeError(f"{value!r} must be greater than 0")
        return v

    return parse


def _format_timing(timing, fmt: str, fps: float | None) -> str:
    if fmt == "json":
        return json.dumps(timing.to_dict(fps), indent=1) + "\n"
    if fmt == "textgrid":
        return timing.to_textgrid()
    return timing.to_tsv()


# -- commands ------------------------------------------------------------------------------------


def cmd_tts(args: argparse.Namespace) -> int:
    from talkinghead.files import check_output_path, write_text_atomic
    from talkinghead.speech.audio import write_wav
    from talkinghead.speech.tts import speak

    source = _read_text_arg(args.text, args.text_file)
    check_output_path(args.output)
    if args.timing:
        check_output_path(args.timing)
    speech = speak(source, voice=args.voice)
    write_wav(speech.audio, args.output)
    if args.timing:
        write_text_atomic(args.timing, json.dumps(speech.timing.to_dict(args.fps), indent=1) + "\n")
    print(
        f"{args.output}: {speech.audio.duration:.2f} s, {len(speech.timing.words)} words, "
        f"{len(speech.timing.phone_labels(spoken_only=True))} phones ({speech.engine})",
        file=sys.stderr,
    )
    return 0


def cmd_align(args: argparse.Namespace) -> int:
    from talkinghead.files import check_output_path, write_text_atomic
    from talkinghead.speech.align import align_file

    transcript = None if args.no_transcript else _read_text_arg(args.text, args.text_file, "transcript")
    if transcript is not None:
        from talkinghead.markup import strip_tags

        transcript = strip_tags(transcript)
    if args.output:
        check_output_path(args.output)
    timing = align_file(args.media, transcript)
    out = _format_timing(timing, args.format, args.fps)
    if args.output:
        write_text_atomic(args.output, out)
        print(
            f"{args.output}: {len(timing.words)} words, {len(timing.phone_labels(spoken_only=True))} phones",
            file=sys.stderr,
        )
    else:
        sys.stdout.write(out)
    return 0


def _mouth_size(value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not WxH, e.g. 128x96") from None
    if w < 16 or h < 16 or w > 1024 or h > 1024:
        raise argparse.ArgumentTypeError(f"{value!r}: width and height must be within 16..1024")
    return w, h


SMALL_DATABASE_FRAMES = 10_000
"""Below this many frames ``build`` suggests ``optimize``: the default weights were chosen on a 22,500-frame
database, and every database of 1,200–2,400 frames measured selected better with its own (README,
``benchmarks/optimize_other.py``)."""


def cmd_build(args: argparse.Namespace) -> int:
    from talkinghead.database.build import BuildSettings, build_speaker

    settings = BuildSettings(mouth_size=args.mouth_size, av_sync=not args.no_av_sync)
    report = build_speaker(
        args.recordings,
        args.output,
        settings=settings,
        workers=args.workers,
        resume=args.resume,
        progress=True,
    )
    print(
        f"{report.path}: {report.utterances} utterances, {report.frames} frames in {report.seconds:.0f} s "
        f"({report.frames_per_second:.1f} frames/s; {report.reused} utterances reused)",
        file=sys.stderr,
    )
    for w in report.warnings:
        print(f"  warning: {w}", file=sys.stderr)
    if report.skipped:
        print(f"skipped {len(report.skipped)} recordings:", file=sys.stderr)
        for s in report.skipped:
            print(f"  {s.utterance} ({s.source}): {s.reason}", file=sys.stderr)
    if report.utterances > 1 and report.frames < SMALL_DATABASE_FRAMES:
        print(
            f"hint: a database this small selects better with weights tuned for it: "
            f"talkinghead optimize --speaker {report.path} -o {report.path}/weights.json --apply",
            file=sys.stderr,
        )
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from talkinghead.database.store import info, open_speaker

    data = info(open_speaker(args.speaker))
    if args.json:
        print(json.dumps(data, indent=1, default=str))
        return 0
    print(f"{data['path']}  (format {data['format_version']})")
    print(
        f"  {data['utterances']} utterances, {data['frames']} frames ({data['valid_frames']} with a face), {data['fps']:g} fps"
    )
    print(
        f"  mouth images {data['mouth_size'][0]}x{data['mouth_size'][1]}; expressions {data['expressions']}"
    )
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
    lips = data["audio_lip_model"]
    if lips is None:
        print("  audio lip model: none (recorded speech drives the selection by its phones only)")
    else:
        heard = lips.get("held_out_r")
        sound = lips.get("sound_only_held_out_r")
        parts = [] if heard is None else [f"{lips.get('kind')}, from sound and phones {heard}"]
        if sound is not None:
            parts.append(f"{lips.get('sound_only_kind')}, from the sound alone {sound}")
        print("  audio lip model: held-out r with the measured outer lip height: " + "; ".join(parts))
    return 0


def _progress_to(bar) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that drives the tqdm ``bar``."""

    def update(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    return update


def cmd_say(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from talkinghead.database.store import open_speaker
    from talkinghead.export.composite_debug import CompositeDebugWriter
    from talkinghead.export.cues import cues_json, cues_tsv, mouth_cues
    from talkinghead.export.timeline import TimelineBuilder
    from talkinghead.export.video import VideoWriter
    from talkinghead.files import check_output_path, write_text_atomic
    from talkinghead.synthesis.pipeline import Synthesizer

    if args.speaker is not None and args.rebuild_default:
        raise InputError("--rebuild-default rebuilds the built-in default speaker; leave out --speaker")
    check_output_path(args.output)
    for extra in (args.timeline, args.cues):
        if extra:
            check_output_path(extra)
    if args.cues and not args.cues.endswith((".json", ".tsv")):
        raise InputError(f"{args.cues}: --cues takes a .json or .tsv file name")
    voice_ready = None
    if not args.audio:  # the voice loads while the speaker opens
        from talkinghead.speech.tts import preload

        voice_ready = preload(args.voice)
    if args.speaker is None:  # the built-in synthetic speaker, built once and cached
        from talkinghead.studio.default import open_default_speaker

        speaker = open_default_speaker(
            rebuild=args.rebuild_default, notify=lambda line: print(line, file=sys.stderr)
        )
    else:
        speaker = open_speaker(args.speaker)
    synth = Synthesizer(speaker, _weights_arg(args.weights), junctions=args.junctions)
    if args.audio:
        from talkinghead.speech.audio import load_audio

        if args.text is not None or args.text_file:
            raise InputError("give either TEXT (spoken by the TTS) or --audio with --transcript, not both")
        text = None
        plans: Iterable = [synth.plan_audio(load_audio(args.audio, rate=None), args.transcript, args.fps)]
    else:
        if args.transcript:
            raise InputError("--transcript goes with --audio")
        text = _read_text_arg(args.text, args.text_file)
    if voice_ready is not None:
        voice_ready.result()
    fps = float(args.fps or speaker.fps)
    timeline = TimelineBuilder(speaker, fps) if args.timeline else None
    cues: list = []
    duration = 0.0
    segments = 0
    words = tqdm(desc="say", unit="word", disable=text is None, leave=False)
    if text is not None:  # spoken (and its words checked) part by part inside the writer
        plans = synth.stream_text(text, voice=args.voice, fps=args.fps, progress=_progress_to(words))
    debug = CompositeDebugWriter(args.debug_composite, speaker) if args.debug_composite else contextlib.nullcontext()
    with words, debug, VideoWriter(args.output, fps) as video:
        for plan in plans:
            video.add_audio(plan.audio)
            for frame in synth.frames(plan, start=video.frames, debug=debug.add if args.debug_composite else None):
                video.add_frame(frame)
            if timeline is not None:
                timeline.add(plan)
            cues += [
                replace(c, start=c.start + duration, end=c.end + duration) for c in mouth_cues(plan.timing)
            ]
            duration += plan.frame_count / fps
            segments += len(plan.selection.segments)
    if timeline is not None:
        write_text_atomic(args.timeline, json.dumps(timeline.report(), indent=1) + "\n")
    if args.cues:
        text_out = (
            cues_json(cues, duration, str(args.audio or ""))
            if args.cues.endswith(".json")
            else cues_tsv(cues)
        )
        write_text_atomic(args.cues, text_out)
    print(
        f"{args.output}: {video.frames} frames at {fps:g} fps, {duration:.2f} s, "
        f"mean segment {video.frames / max(segments, 1):.1f} frames",
        file=sys.stderr,
    )
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path as _Path

    from talkinghead.database.store import open_speaker
    from talkinghead.evaluate.compare import METHODS, evaluate

    weights = _weights_arg(args.weights)  # a bad weights file is refused before any work
    speaker = open_speaker(args.speaker)
    report = evaluate(
        speaker,
        args.recordings,
        weights=weights,
        plots=_Path(args.plots) if args.plots else None,
        progress=lambda name: print(f"evaluating {name}", file=sys.stderr),
        composite=not args.no_composite,
    )
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    keys = (
        "closure_match_rate",
        "closure_match_rate_bilabial",
        "closure_offset_mean",
        "r_tp",
        "f_tp",
        "r_h",
        "r_pca",
        "silence_open_rate_synth",
    )
    print(f"{report['recordings']} recordings against {report['speaker']}")
    width = max(map(len, keys)) + 2
    print(f"{'method':18s}" + "".join(f"{k:>{width}s}" for k in keys))
    for m in METHODS:
        row = report["summary"][m]
        print(
            f"{m:18s}"
            + "".join(f"{row.get(k) if row.get(k) is None else round(row[k], 3):>{width}}" for k in keys)
        )
    look = report["composite"]
    if look is not None:
        print("rendered look (seam excess ΔE, flicker ΔE, sharpness): "
              + ", ".join(f"{k} {look['synthesized'][k]} against {look['real'][k]} ({look['ratio'][k]}×)"
                          for k in look["ratio"]))  # fmt: skip
    for s in report["skipped"]:
        print(f"skipped: {s}", file=sys.stderr)
    return 0


def _weights_arg(path: str | None):
    """The unit-selection weights of a ``--weights FILE`` (checked), or None: the speaker's."""
    if path is None:
        return None
    from talkinghead.optimize.weightsfile import read_weights

    return read_weights(path)


def cmd_optimize(args: argparse.Namespace) -> int:
    from talkinghead.optimize.run import optimize_speaker

    def generation(r) -> None:
        print(
            f"generation {r.generation}/{r.generations}: {r.evaluations} evaluations, "
            f"front {r.front} points, best similarity {r.best_similarity:.3f}, "
            f"{r.evaluations_per_second:.2f} evaluations/s",
            file=sys.stderr,
        )

    report = optimize_speaker(
        args.speaker,
        args.train,
        args.output,
        test=args.test or (),
        plots=args.plots,
        search=[s for s in args.search.split(",") if s.strip()],
        population=args.population,
        generations=args.generations,
        database=args.database_sentences,
        workers=args.workers,
        seed=args.seed,
        apply=args.apply,
        resume=args.resume,
        progress=lambda msg: print(msg, file=sys.stderr),
        generation_progress=generation,
    )
    c, b = report["chosen"], report["before"]
    print(f"{args.output}: {report['run']['evaluations']} evaluations in {report['run']['seconds']:.0f} s, "
          f"front {len(report['front'])} points", file=sys.stderr)  # fmt: skip
    print("weights: " + ", ".join(f"{k}={v:.4g}" for k, v in c["weights"].items()))
    for name, row in (("training chosen", c), ("training before", b), *(
        (f"test {k}", report["test"][k]) for k in ("chosen", "before") if "test" in report
    )):  # fmt: skip
        print(f"{name:16s} " + "  ".join(
            f"{k} {row[k]:.3f}" if row.get(k) is not None else f"{k} -"
            for k in ("r_pca", "r_h", "closure_match_rate", "r_tp", "tc_avg", "sl_avg", "vc_avg")
        ))  # fmt: skip
    if args.apply:
        print(f"applied to {report['applied']}", file=sys.stderr)
    return 0


# -- parser --------------------------------------------------------------------------------------


def cmd_studio_plan(args: argparse.Namespace) -> int:
    from talkinghead.studio.plan import DEFAULT_SENTENCES, make_plan, plan_coverage, plan_minutes, write_plan

    n = DEFAULT_SENTENCES if args.sentences is None else args.sentences
    takes = make_plan(n, conversation=not args.no_conversation)
    path = write_plan(takes, args.output)
    cov = plan_coverage(takes).to_dict()
    print(
        f"{path}: {len(takes)} takes ({n} sentences × 3 expressions"
        f"{'' if args.no_conversation else ' + conversation'}), {plan_minutes(takes):.0f} min of recording; "
        f"phones {cov['phones_covered']}/{cov['phones_in_english']}, "
        f"viseme pairs {cov['viseme_pairs_covered']}/{cov['viseme_pairs_in_english']}",
        file=sys.stderr,
    )
    return 0


def cmd_studio_coverage(args: argparse.Namespace) -> int:
    from talkinghead.studio.corpus import coverage
    from talkinghead.studio.coverage import report
    from talkinghead.studio.plan import plan_coverage, read_plan

    cov = plan_coverage(read_plan(args.plan)) if args.plan else coverage()
    sys.stdout.write(json.dumps(cov.to_dict(), indent=1) + "\n" if args.json else report(cov))
    return 0


def cmd_studio_record(args: argparse.Namespace) -> int:
    from talkinghead.studio.record import serve

    serve(args.plan, args.output, host=args.host, port=args.port, open_browser=not args.no_browser,
          log=lambda m: print(m, file=sys.stderr))  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="talkinghead",
        description="A photo-realistic, expressive talking head driven by text or speech.",
    )
    parser.add_argument("--version", action="version", version=f"talkinghead {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what happens")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("tts", help="speak text (with tags) to a WAV file, with its phone timing")
    p.add_argument("text", nargs="?", help="text with optional tags, or - for standard input")
    p.add_argument("--text-file", help="read the text from this UTF-8 file")
    p.add_argument("-o", "--output", required=True, help="WAV file to write")
    p.add_argument("--voice", default="joe", choices=["joe", "espeak"], help="TTS engine (default: joe)")
    p.add_argument("--timing", help="also write words and phones with their times as JSON")
    p.add_argument("--fps", type=_positive(float), help="with --timing: add the phone of every video frame")
    p.set_defaults(func=cmd_tts)

    p = sub.add_parser("align", help="time the words and phones of recorded speech (forced alignment)")
    p.add_argument("media", help="audio or video file (any container PyAV reads)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--text", help="the transcript")
    g.add_argument("--text-file", help="read the transcript from this UTF-8 file")
    g.add_argument("--no-transcript", action="store_true", help="recognise phones without a transcript")
    p.add_argument("--format", default="json", choices=["json", "textgrid", "tsv"], help="output format")
    p.add_argument("-o", "--output", help="file to write (default: standard output)")
    p.add_argument(
        "--fps", type=_positive(float), help="JSON: add the phone of every video frame at this rate"
    )
    p.set_defaults(func=cmd_align)

    p = sub.add_parser("build", help="analyse recordings into a speaker database")
    p.add_argument(
        "recordings", nargs="+", help="folders of videos (with sidecar transcripts) or .jsonl manifests"
    )
    p.add_argument("-o", "--output", required=True, help="speaker database folder to write")
    p.add_argument(
        "--workers", type=int, default=max(1, min(os.cpu_count() or 1, 4)), help="worker processes"
    )
    p.add_argument("--resume", action="store_true", help="reuse what an interrupted build finished")
    p.add_argument("--mouth-size", type=_mouth_size, default=(128, 96), help="normalized mouth image WxH")
    p.add_argument(
        "--no-av-sync",
        action="store_true",
        help="keep every recording's audio timing as it is (by default a clear audio–video offset, "
        "found from the lips and the loudness, is corrected and reported)",
    )
    p.set_defaults(func=cmd_build)

    p = sub.add_parser("say", help="make the talking head say a text (or lip-sync recorded speech)")
    p.add_argument("text", nargs="?", help="text with optional tags, or - for standard input")
    p.add_argument("--text-file", help="read the text from this UTF-8 file")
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
    p.add_argument("--fps", type=_positive(float), help="output frame rate (default: the speaker's)")
    p.add_argument(
        "--timeline", help="write the selected database frame, costs and junctions per frame (JSON)"
    )
    p.add_argument("--cues", help="write mouth cues in Rhubarb Lip Sync's format (.json or .tsv)")
    p.add_argument(
        "--junctions",
        default="morph",
        choices=["morph", "blend", "cut"],
        help="junctions of selected segments with a large visual difference: morph them (default), "
        "cross-dissolve them (blend, for comparison) or cut every junction",
    )
    p.add_argument("--weights", help="unit-selection weights file (from talkinghead optimize) to use")
    p.add_argument(
        "--debug-composite",
        metavar="DIR",
        help="write per frame the background view, the selected and relit mouth, the light gain and the "
        "pasting masks into this new folder (PNG, frames.jsonl)",
    )
    p.set_defaults(func=cmd_say)

    p = sub.add_parser("evaluate", help="objective lip-sync scores against real recordings (sec. 5.1)")
    p.add_argument("--speaker", required=True, help="speaker database folder")
    p.add_argument("recordings", nargs="+", help="recordings left out of the database (folders or manifests)")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.add_argument("--plots", help="write trajectory plots (Fig. 2.18, 5.2) into this folder")
    p.add_argument("--weights", help="unit-selection weights file (from talkinghead optimize) to use")
    p.add_argument(
        "--no-composite",
        action="store_true",
        help="score the lip sync only: do not render the selections and measure their seams and sharpness",
    )
    p.set_defaults(func=cmd_evaluate)

    from talkinghead.optimize.space import (
        DEFAULT_DATABASE_SENTENCES,
        DEFAULT_GENERATIONS,
        DEFAULT_POPULATION,
        PARAMETERS,
        WEIGHTS_ONLY,
    )

    p = sub.add_parser("optimize", help="Pareto-optimise the unit-selection weights (sec. 2.3.2)")
    p.add_argument("--speaker", required=True, help="speaker database folder")
    p.add_argument(
        "--train",
        nargs="+",
        default=[],
        help="training recordings left out of the database (without them: only held-out database sentences)",
    )
    p.add_argument("--test", nargs="+", help="test recordings: report chosen vs current weights on them")
    p.add_argument("-o", "--output", required=True, help="weights file to write (JSON)")
    p.add_argument("--plots", help="write Fig. 2.16 a, b and Fig. 2.17 into this folder")
    p.add_argument("--generations", type=int, default=DEFAULT_GENERATIONS, help="NSGA-II generations")
    p.add_argument("--population", type=int, default=DEFAULT_POPULATION, help="individuals per generation")
    p.add_argument(
        "--search",
        default=",".join(WEIGHTS_ONLY),
        help=f"comma-separated parameters to search, of {','.join(PARAMETERS)} (default: the 4 weights)",
    )
    p.add_argument(
        "--database-sentences",
        type=int,
        default=DEFAULT_DATABASE_SENTENCES,
        help="database sentences added to the training set, each left out of the database while it "
        f"is selected for (leave-one-out; default {DEFAULT_DATABASE_SENTENCES}, 0: only --train)",
    )
    p.add_argument("--seed", type=int, default=1, help="random seed of the genetic algorithm")
    p.add_argument(
        "--workers", type=int, default=max(1, min(os.cpu_count() or 1, 4)), help="worker processes"
    )
    p.add_argument("--apply", action="store_true", help="also write the weights into the speaker.json")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from its checkpoint")
    p.set_defaults(func=cmd_optimize)

    p = sub.add_parser("info", help="describe a speaker database")
    p.add_argument("speaker", help="speaker database folder")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("studio", help="record your own speaker: prompt corpus, session plan, recording page")
    studio = p.add_subparsers(dest="studio_command", required=True, metavar="STUDIO_COMMAND")
    q = studio.add_parser("plan", help="write a recording session (the thesis' protocol) as a manifest")
    q.add_argument("-n", "--sentences", type=int, help="sentences, chosen for coverage (default 150)")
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
    q.add_argument("--port", type=int, default=8765)
    q.add_argument("--host", default="127.0.0.1", help="address to serve on (the camera needs localhost)")
    q.add_argument("--no-browser", action="store_true", help="do not open a browser")
    q.set_defaults(func=cmd_studio_record)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return args.func(args)
    except InputError as exc:
        print(f"talkinghead {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"talkinghead {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
