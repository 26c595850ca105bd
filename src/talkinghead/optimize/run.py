"""``talkinghead optimize`` as a library call: recordings in, ``weights.json`` (and plots) out.

:func:`optimize_speaker` ties the pieces together (thesis sec. 2.3.2, 2.4.2):

1. analyse the training (and test) recordings once, up front, with the database's own models
   (:mod:`talkinghead.optimize.training`; refused when they are part of the database);
2. run NSGA-II over the searched weights, every individual scored by the FIDM on the training
   sentences (:mod:`talkinghead.optimize.pareto`, :mod:`talkinghead.optimize.objectives`);
3. choose the front point most similar to the real sequences (mean of r_pca and r_h, Fig. 2.17) among
   those not worse on closure match than the speaker's current weights, and keep the current weights unless
   it beats them on the training sentences;
4. write ``weights.json`` (:mod:`talkinghead.optimize.weightsfile`), the figures
   (:mod:`talkinghead.optimize.plots`) and, when asked, the weights into the speaker's ``speaker.json``.

The work folder ``OUTPUT.work/`` beside the output holds the analysis cache and the per-generation
checkpoint; ``resume=True`` continues an interrupted run from it. It is removed when the run ends.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from talkinghead import __version__
from talkinghead.analysis.recordings import discover
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.files import check_output_path
from talkinghead.models.weights import Weights
from talkinghead.optimize.objectives import TrainingData, evaluate_sentences, evaluate_weights
from talkinghead.optimize.pareto import (
    SIGNIFICANCE,
    GenerationReport,
    RunResult,
    improves,
    paired_gain,
    remove_work,
    run_nsga2,
)
from talkinghead.optimize.plots import plot_run
from talkinghead.optimize.space import (
    DEFAULT_DATABASE_SENTENCES,
    DEFAULT_GENERATIONS,
    DEFAULT_POPULATION,
    WEIGHTS_ONLY,
    SearchSpace,
    search_space,
)
from talkinghead.optimize.training import LeftOut, database_sentences, load_left_out, speaker_identity
from talkinghead.optimize.weightsfile import apply_to_speaker, write_weights
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.morph import linked_rows
from talkinghead.synthesis.render import default_background


def work_folder(output: str | os.PathLike) -> Path:
    """The work folder of a run writing ``output``: ``OUTPUT.work/`` beside it."""
    p = Path(output)
    return p.with_name(p.name + ".work")


def training_data(speaker: Speaker, sentences: Sequence[LeftOut], weights: Weights) -> TrainingData:
    """The picklable evaluation context of ``sentences`` on ``speaker``'s database."""
    f = speaker.frames
    return TrainingData(
        index=SelectionIndex.from_speaker(speaker, weights, background=default_background(speaker)),
        inner_height=f.inner_height,
        outer_height=f.outer_height,
        pca=f.pca,
        sentences=tuple(sentences),
        mouth_width=speaker.view_mouth_width,
        linked=linked_rows(speaker),
    )


def _searched(space: SearchSpace, weights: Weights) -> dict[str, Any]:
    return {n: getattr(weights, n) for n in space.names}


def _front_table(result: RunResult) -> list[dict[str, Any]]:
    rows = []
    for i in result.front:
        w = result.space.decode(result.X[i])
        rows.append({"weights": _searched(result.space, w), **result.evaluations[i].to_dict(),
                     "generation": int(result.born[i])})  # fmt: skip
    return rows


def optimize_speaker(
    speaker_dir: str | os.PathLike,
    train: Sequence[str | os.PathLike],
    output: str | os.PathLike,
    *,
    test: Sequence[str | os.PathLike] = (),
    plots: str | os.PathLike | None = None,
    search: Sequence[str] = WEIGHTS_ONLY,
    population: int = DEFAULT_POPULATION,
    generations: int = DEFAULT_GENERATIONS,
    database: int = DEFAULT_DATABASE_SENTENCES,
    workers: int = 1,
    seed: int = 1,
    apply: bool = False,
    resume: bool = False,
    progress: Callable[[str], None] | None = None,
    generation_progress: Callable[[GenerationReport], None] | None = None,
) -> dict[str, Any]:
    """Optimise the unit-selection weights of a speaker on left-out ``train`` recordings.

    ``database`` sentences of the database itself join the training set, each held out
    (leave-one-utterance-out) when it is selected for; without ``train`` recordings they are the whole
    training set (a speaker recorded once, with nothing left out). Writes ``output`` (a weights file), the figures
    into ``plots`` and, with ``apply``, the chosen weights into the speaker's ``speaker.json``; returns
    the report written to ``output``.
    """
    t_start = time.perf_counter()
    out = check_output_path(output)
    _check_request(train, test, plots, database)
    if population < 4 or generations < 1 or workers < 1 or database < 0:
        raise InputError(
            "--population must be ≥ 4, --generations and --workers ≥ 1, --database-sentences ≥ 0"
        )
    speaker = open_speaker(speaker_dir)
    base = speaker.meta.selection_weights()
    space = search_space(search, base)
    work = work_folder(out)
    if not resume and work.exists():
        shutil.rmtree(work, ignore_errors=True)
    say = progress or (lambda msg: None)

    sets = _left_out_sets(speaker, train, test, work / "analysis", workers, say)
    t_analysis = time.perf_counter() - t_start
    held_out = database_sentences(speaker, database)
    data = training_data(speaker, [*sets.train, *held_out], base)
    reference, base_similarities = evaluate_sentences(data, base)
    fingerprint = {
        "talkinghead": __version__,
        "speaker": speaker_identity(speaker),
        "training": [[s.name, len(s)] for s in sets.train],
        "database_sentences": [s.exclude for s in held_out],
    }
    try:
        result = run_nsga2(data, space, population=population, generations=generations, workers=workers,
                           seed=seed, work=work, resume=resume, fingerprint=fingerprint,
                           progress=generation_progress, closure_floor=reference.closure_match_rate)  # fmt: skip
    except KeyboardInterrupt:
        say(f"interrupted: the checkpoint of the last finished generation is in {work}; "
            "run the same command with --resume to continue")  # fmt: skip
        raise
    choice = choose_weights(data, space, result, base, reference, base_similarities, say)
    report = _report(speaker, space, result, base, reference, choice, sets, held_out, data)
    report["run"] |= {"population": population, "seed": seed, "workers": workers,
                      "analysis_seconds": round(t_analysis, 2)}  # fmt: skip
    if sets.test:
        test_data = dataclasses.replace(data, sentences=tuple(sets.test))
        report["test"] = {
            "recordings": [s.name for s in sets.test],
            "skipped": sets.test_skipped,
            "chosen": evaluate_weights(test_data, choice.weights).to_dict(),
            "before": evaluate_weights(test_data, base).to_dict(),
        }
    if plots is not None:
        report["plots"] = [str(p) for p in plot_run(Path(plots), result, reference, kept=choice.kept)]
    report["run"]["seconds"] = round(time.perf_counter() - t_start, 2)
    write_weights(out, choice.weights, report)
    if apply:
        report["applied"] = str(apply_to_speaker(speaker.path, choice.weights))
    remove_work(work)
    return report


def _check_request(
    train: Sequence[str | os.PathLike],
    test: Sequence[str | os.PathLike],
    plots: str | os.PathLike | None,
    database: int,
) -> None:
    """Refuse a run that cannot be done before any work: a plots path that is a file, an empty
    training set, missing recordings or folders without videos."""
    if plots is not None:
        plots_dir = Path(plots)
        if plots_dir.exists() and not plots_dir.is_dir():
            raise InputError(f"{plots_dir}: is a file; --plots takes a folder")
        if not plots_dir.absolute().parent.is_dir():
            raise InputError(f"{plots_dir}: the folder {plots_dir.absolute().parent} does not exist")
    if not train and database <= 0:
        raise InputError(
            "the training set is empty: give --train recordings left out of the database, "
            "or database sentences to hold out (--database-sentences N)"
        )
    if train:
        discover(list(train))
    if test:
        discover(list(test))


@dataclass(frozen=True)
class _Sets:
    """The analysed training and test recordings, and the ones skipped."""

    train: list[LeftOut]
    skipped: list[str]
    test: list[LeftOut]
    test_skipped: list[str]


def _left_out_sets(
    speaker: Speaker,
    train: Sequence[str | os.PathLike],
    test: Sequence[str | os.PathLike],
    cache: Path,
    workers: int,
    say: Callable[[str], None],
) -> _Sets:
    """The training and test recordings analysed with the speaker's models (kept apart)."""

    def load(paths: Sequence[str | os.PathLike], what: str) -> tuple[list[LeftOut], list[str]]:
        if not paths:
            return [], []
        return load_left_out(speaker, paths, cache=cache, workers=workers, what=what,
                             progress=lambda n: say(f"analysed {n}"))  # fmt: skip

    train_set, skipped = load(train, "training")
    test_set, test_skipped = load(test, "test")
    both = sorted({s.name for s in train_set} & {s.name for s in test_set})
    if both:
        raise InputError(f"{', '.join(both[:5])}: in both the training and the test set; keep them apart")
    return _Sets(train_set, skipped, test_set, test_skipped)


@dataclass(frozen=True)
class WeightsChoice:
    """The weights a run chose (the current ones when ``kept``), their scores, and the front's best."""

    weights: Weights
    scores: Any
    kept: bool
    front_best: Weights
    gain: Any


def choose_weights(
    data: TrainingData,
    space: SearchSpace,
    result: RunResult,
    base: Weights,
    reference: Any,
    base_similarities: Any,
    say: Callable[[str], None],
) -> WeightsChoice:
    """The front's best point, unless it is not better than the current weights, or not clearly."""
    front_best = space.decode(result.X[result.chosen])
    kept = not improves(result.evaluations[result.chosen], reference)
    gain = paired_gain(evaluate_sentences(data, front_best)[1], base_similarities)
    if kept:
        say("no point of the Pareto front is more similar to the real sequences than the current "
            "weights on the training sentences: keeping the current weights")  # fmt: skip
    elif not gain.clear:
        kept = True
        say(f"the front's best is more similar than the current weights by {gain.mean:+.4f} ± "
            f"{gain.standard_error:.4f} per sentence ({gain.sentences} sentences), within the noise "
            f"(< {SIGNIFICANCE:g} standard errors): keeping the current weights")  # fmt: skip
    if kept:
        return WeightsChoice(base, reference, True, front_best, gain)
    return WeightsChoice(front_best, result.evaluations[result.chosen], False, front_best, gain)


def _report(
    speaker: Speaker,
    space: SearchSpace,
    result: RunResult,
    base: Weights,
    reference: Any,
    choice: WeightsChoice,
    sets: _Sets,
    held_out: Sequence[LeftOut],
    data: TrainingData,
) -> dict[str, Any]:
    """The report a weights file holds beside its weights."""
    return {
        "speaker": str(speaker.path),
        "searched": list(space.names),
        "chosen": {"weights": _searched(space, choice.weights), **choice.scores.to_dict()},
        "before": {"weights": _searched(space, base), **reference.to_dict()},
        "kept_current_weights": choice.kept,
        "similarity_gain": choice.gain.to_dict(),
        "front_best": {
            "weights": _searched(space, choice.front_best),
            **result.evaluations[result.chosen].to_dict(),
        },
        "selection_criterion": "max over the Pareto front of (r_pca + r_h) / 2 among the points whose "
        "closure match is not below the current weights', on the training sentences; the current weights "
        f"are kept unless that point beats them so, by more than {SIGNIFICANCE:g} standard errors of the "
        "paired per-sentence gain",
        "training": {
            "recordings": [s.name for s in sets.train],
            "database_sentences": [s.exclude for s in held_out],
            "frames": data.frames,
            "skipped": sets.skipped,
        },
        "run": {
            "generations": result.generations,
            "evaluations": len(result.evaluations),
            "evaluation_seconds": round(result.seconds, 2),
            "evaluations_per_second": round(result.evaluations_per_second, 3),
        },
        "front": _front_table(result),
    }
