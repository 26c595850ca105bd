"""NSGA-II over the unit-selection weights, the Pareto front and its best point (thesis sec. 2.3.2,
2.4.2, Fig. 2.14, 2.16, 2.17).

The genetic algorithm is pymoo's NSGA-II driven through its ask/tell interface, one generation at a
time: :func:`run_nsga2` asks for a population of weight vectors, scores every individual on the
training sentences (:func:`talkinghead.optimize.objectives.evaluate_weights`, in a process pool), tells
the algorithm the FIDM objectives ``(TC_avg, −SL_avg, VC_avg)`` (Eq. 2.12–2.14) and, after every
generation, writes a checkpoint (the pickled algorithm with its random generator, and every
evaluation so far) atomically, so an interrupted run resumes where it stopped and ends exactly as an
uninterrupted one.

The Pareto front is the set of non-dominated points among *all* individuals evaluated in the run
(:func:`non_dominated`); on it the point with the highest similarity with the real sequences
(:attr:`~talkinghead.optimize.objectives.Evaluation.similarity`: the mean of r_pca and r_h of
Eq. 2.16) among those not worse on closure match (Eq. 5.1) than the current weights is chosen
(:func:`choose`, Fig. 2.17). The speaker's
current weights are an individual of the first generation, and :func:`improves` keeps them unless
the chosen point is more similar and not worse on closures on the training sentences: the optimiser
never hands back weights that did worse where it could measure them.
"""

from __future__ import annotations

import math
import os
import pickle
import shutil
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from talkinghead.analysis.stages import stopping
from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.optimize.objectives import Evaluation, TrainingData, evaluate_weights
from talkinghead.optimize.space import SearchSpace

CHECKPOINT = "state.pkl"
CHECKPOINT_VERSION = 1


# --------------------------------------------------------------------------------------------------
# the front and the choice


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Boolean mask of the rows of ``F`` ``(E, M)`` (minimised) that no other row dominates.

    ``a`` dominates ``b`` when ``a ≤ b`` in every objective and ``a < b`` in one. Of identical rows
    only the first is kept. Rows with a NaN are dominated.
    """
    F = np.asarray(F, dtype=np.float64)
    if F.ndim != 2:
        raise ValueError(f"F must be (points, objectives), got shape {F.shape}")
    finite = np.isfinite(F).all(axis=1)
    keep = finite.copy()
    for i in np.flatnonzero(finite):
        others = F[finite]
        le = (others <= F[i]).all(axis=1)
        lt = (others < F[i]).any(axis=1)
        if (le & lt).any():
            keep[i] = False
    # identical points: keep the first
    for i in np.flatnonzero(keep):
        same = np.flatnonzero(keep & (F[i] == F).all(axis=1))
        keep[same[same > i]] = False
    return keep


def _closure_kept(e: Evaluation, floor: float) -> bool:
    """``e``'s closure match is at least ``floor`` (always when either is undefined)."""
    if not (math.isfinite(floor) and math.isfinite(e.closure_match_rate)):
        return True
    return e.closure_match_rate >= floor - 1e-12


def choose(evaluations: Sequence[Evaluation], front: Sequence[int], closure_floor: float = math.nan) -> int:
    """The index (into ``evaluations``) of the front point with the highest similarity (mean of r_pca
    and r_h) among those whose closure match is at least ``closure_floor`` (the current weights'
    on the same sentences); all front points when none is. Ties go to the higher r_h, then the
    lower target cost.

    Why a bound and not a term of the mean: closures are judged by themselves in sec. 5.1 (they "may
    be the single most important criterion", sec. 2.3.2), while whole-trajectory correlations hardly see
    whether the lips close for a bilabial; ranked by a mean, the choice traded one for the other
    and swung between them from run to run (``benchmarks/optimize_grid.py``).
    """
    if not front:
        raise ValueError("the Pareto front is empty")

    def key(i: int) -> tuple[float, float, float]:
        e = evaluations[i]
        r_h = e.r_h if math.isfinite(e.r_h) else -math.inf
        return (e.similarity, r_h, -e.tc_avg)

    allowed = [i for i in front if _closure_kept(evaluations[i], closure_floor)]
    return max(allowed or list(front), key=key)


def improves(candidate: Evaluation, base: Evaluation) -> bool:
    """Whether ``candidate`` (the chosen front point) should replace ``base`` (the speaker's current
    weights), on the same training sentences: more similar (mean of r_pca and r_h) and not worse on
    closure match. Otherwise the current weights stay (a run then reports that the front held
    nothing better). NaN similarity never improves.
    """
    return bool(candidate.similarity > base.similarity and _closure_kept(candidate, base.closure_match_rate))


SIGNIFICANCE = 2.0
"""How many standard errors the chosen point's mean per-sentence gain in similarity must reach to
replace the current weights: below it the gain is within what the choice of sentences gives."""


@dataclass(frozen=True)
class Gain:
    """The paired per-sentence difference in similarity, candidate − current weights."""

    mean: float
    standard_error: float
    sentences: int

    @property
    def clear(self) -> bool:
        """Whether the gain exceeds :data:`SIGNIFICANCE` standard errors (never with under 2 sentences)."""
        return bool(self.sentences >= 2 and self.mean > SIGNIFICANCE * self.standard_error)

    def to_dict(self) -> dict[str, float | int | None]:
        return {
            "mean": round(self.mean, 5) if math.isfinite(self.mean) else None,
            "standard_error": round(self.standard_error, 5) if math.isfinite(self.standard_error) else None,
            "sentences": self.sentences,
            "required_standard_errors": SIGNIFICANCE,
        }


def paired_gain(candidate: np.ndarray, base: np.ndarray) -> Gain:
    """:class:`Gain` of per-sentence similarities ``candidate`` over ``base`` (same sentences; NaNs left out)."""
    d = np.asarray(candidate, dtype=np.float64) - np.asarray(base, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size < 2:
        return Gain(float(d.mean()) if d.size else math.nan, math.nan, int(d.size))
    return Gain(float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size)), int(d.size))


def front_order(evaluations: Sequence[Evaluation], front: Sequence[int]) -> list[int]:
    """The front's points ordered along the visual-difference axis (``VC_avg``, as Fig. 2.17)."""
    return sorted(front, key=lambda i: (evaluations[i].vc_avg, evaluations[i].tc_avg))


# --------------------------------------------------------------------------------------------------
# parallel evaluation


_WORKER: tuple[TrainingData, SearchSpace] | None = None


def _init_worker(data: TrainingData, space: SearchSpace) -> None:
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles an interrupt
    threadpool_limits(1)  # one process per core
    _WORKER = (data, space)


def _evaluate_genes(x: np.ndarray) -> Evaluation:
    assert _WORKER is not None
    data, space = _WORKER
    return evaluate_weights(data, space.decode(x))


@contextmanager
def evaluator(
    data: TrainingData, space: SearchSpace, workers: int
) -> Iterator[Callable[[np.ndarray], list[Evaluation]]]:
    """A function scoring a batch of individuals ``(B, genes)``: in ``workers`` processes (each gets
    the training data once), or in this process when ``workers`` is 1."""
    if workers <= 1:
        yield lambda X: [evaluate_weights(data, space.decode(x)) for x in X]
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(data, space))
    with stopping(pool):
        yield lambda X: list(pool.map(_evaluate_genes, list(X), chunksize=1))


# --------------------------------------------------------------------------------------------------
# the run


@dataclass
class RunState:
    """Everything a run has done so far (what a checkpoint holds)."""

    fingerprint: dict[str, Any]
    algorithm: Any
    generation: int = 0
    X: list[np.ndarray] = field(default_factory=list)
    evaluations: list[Evaluation] = field(default_factory=list)
    born: list[int] = field(default_factory=list)  # generation of every evaluation (1-based)
    seconds: float = 0.0  # evaluation wall time summed over the sessions of the run


@dataclass(frozen=True)
class GenerationReport:
    """Progress after one generation."""

    generation: int
    generations: int
    evaluations: int
    front: int
    best_similarity: float
    evaluations_per_second: float


@dataclass(frozen=True)
class RunResult:
    """The outcome of :func:`run_nsga2`: every evaluated individual (``X`` genes, ``evaluations``,
    ``born`` generation), the Pareto front (indices, ordered by ``VC_avg``) and the chosen point."""

    space: SearchSpace
    X: np.ndarray
    evaluations: tuple[Evaluation, ...]
    born: np.ndarray
    front: tuple[int, ...]
    chosen: int
    generations: int
    seconds: float

    @property
    def F(self) -> np.ndarray:
        """The minimised objectives ``(E, 3)``."""
        return np.array([e.minimised for e in self.evaluations])

    @property
    def evaluations_per_second(self) -> float:
        return len(self.evaluations) / self.seconds if self.seconds > 0 else math.nan


def _new_algorithm(space: SearchSpace, population: int, seed: int, fps: float) -> Any:
    # heavy: pymoo loads only for an optimisation run
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem

    rng = np.random.default_rng(seed)
    first = space.encode(space.base, fps)  # the speaker's current weights are one individual
    rest = rng.uniform(space.lower, space.upper, size=(population - 1, len(space)))
    algorithm = NSGA2(pop_size=population, sampling=np.vstack([first, rest]), seed=seed)
    problem = Problem(n_var=len(space), n_obj=3, xl=space.lower, xu=space.upper)
    algorithm.setup(problem, termination=("n_gen", 10**9))  # the loop below decides when to stop
    return algorithm


def save_checkpoint(work: Path, state: RunState) -> None:
    """Write ``state`` to ``work/state.pkl`` atomically."""
    work.mkdir(parents=True, exist_ok=True)
    with atomic_path(work / CHECKPOINT) as tmp, open(tmp, "wb") as f:
        pickle.dump({"version": CHECKPOINT_VERSION, "state": state}, f, protocol=pickle.HIGHEST_PROTOCOL)


def load_checkpoint(work: Path, fingerprint: dict[str, Any]) -> RunState | None:
    """The checkpoint in ``work`` if there is one; refuses one made for another run."""
    path = work / CHECKPOINT
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as f:
            payload = pickle.load(f)
        state = payload["state"]
        if payload.get("version") != CHECKPOINT_VERSION or not isinstance(state, RunState):
            raise ValueError("unknown checkpoint version")
    except Exception as exc:  # any unreadable pickle: say so, do not guess
        raise InputError(
            f"{path}: the checkpoint is damaged or from another talkinghead ({type(exc).__name__}); "
            f"remove {work} and start again without --resume"
        ) from None
    if state.fingerprint != fingerprint:
        diff = sorted(k for k in fingerprint if state.fingerprint.get(k) != fingerprint[k])
        raise InputError(
            f"{path}: the checkpoint belongs to another run (different {', '.join(diff)}); "
            f"run without --resume to start again, or give the same settings"
        )
    return state


def run_nsga2(
    data: TrainingData,
    space: SearchSpace,
    *,
    population: int = 24,
    generations: int = 12,
    workers: int = 1,
    seed: int = 1,
    work: Path | None = None,
    resume: bool = False,
    fingerprint: dict[str, Any] | None = None,
    progress: Callable[[GenerationReport], None] | None = None,
    closure_floor: float = math.nan,
) -> RunResult:
    """Run NSGA-II for ``generations`` generations of ``population`` individuals; the chosen point
    as :func:`choose` with ``closure_floor``.

    With ``work``, a checkpoint is written there after every generation; with ``resume`` a run
    continues from it (``fingerprint`` — any JSON-like description of the run's inputs — must match
    the one it was made with). ``progress`` is called after every generation (after the checkpoint).
    """
    if population < 4:
        raise InputError(f"--population {population}: give at least 4 individuals")
    if generations < 1:
        raise InputError(f"--generations {generations}: give at least 1")
    if workers < 1:
        raise InputError(f"--workers {workers}: give at least 1")
    # heavy: pymoo loads only for an optimisation run
    from pymoo.core.evaluator import Evaluator
    from pymoo.problems.static import StaticProblem

    fp = {
        "population": population,
        "seed": seed,
        "search": list(space.names),
        "base": space.base.to_dict(),
        **(fingerprint or {}),
    }
    state = load_checkpoint(work, fp) if (resume and work is not None) else None
    if state is None:
        state = RunState(fingerprint=fp, algorithm=_new_algorithm(space, population, seed, data.index.fps))
    algorithm = state.algorithm
    with evaluator(data, space, workers) as score:
        while state.generation < generations:
            t0 = time.perf_counter()
            pop = algorithm.ask()
            X = np.asarray(pop.get("X"), dtype=np.float64)
            evals = score(X)
            F = np.array([e.minimised for e in evals])
            Evaluator().eval(StaticProblem(algorithm.problem, F=F), pop)
            algorithm.tell(infills=pop)
            state.generation += 1
            state.X.extend(X)
            state.evaluations.extend(evals)
            state.born.extend([state.generation] * len(evals))
            state.seconds += time.perf_counter() - t0
            if work is not None:
                save_checkpoint(work, state)
            if progress:
                progress(_report(state, generations))
    evaluations = tuple(state.evaluations)
    front_mask = non_dominated(np.array([e.minimised for e in evaluations]))
    front = front_order(evaluations, [int(i) for i in np.flatnonzero(front_mask)])
    return RunResult(
        space=space,
        X=np.array(state.X),
        evaluations=evaluations,
        born=np.array(state.born, dtype=np.int64),
        front=tuple(front),
        chosen=choose(evaluations, front, closure_floor),
        generations=state.generation,
        seconds=state.seconds,
    )


def _report(state: RunState, generations: int) -> GenerationReport:
    """The progress of a run after its latest generation (the front of all evaluations so far)."""
    front = np.flatnonzero(non_dominated(np.array([e.minimised for e in state.evaluations])))
    best = max(state.evaluations[i].similarity for i in front)
    return GenerationReport(
        generation=state.generation,
        generations=generations,
        evaluations=len(state.evaluations),
        front=len(front),
        best_similarity=best,
        evaluations_per_second=len(state.evaluations) / max(state.seconds, 1e-9),
    )


def remove_work(work: Path) -> None:
    """Remove the work folder of a finished run (its checkpoint and analysis cache)."""
    if work.is_dir():
        shutil.rmtree(work, ignore_errors=True)
    elif work.exists():
        os.unlink(work)
