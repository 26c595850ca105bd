"""The search space of the Pareto optimisation (thesis sec. 2.3.2): unit-selection weights as genes.

Each individual of the genetic algorithm is a vector ``x`` of real genes, one per searched parameter
of :class:`~talkinghead.models.weights.Weights`:

* the weights of the path cost (Eq. 2.6–2.7) ``wtc``, ``wcc``, ``wccf``, ``wccg`` — searched on a
  log10 scale, since only their ratios matter for the Viterbi path and the useful ratios span
  orders of magnitude (the skip cost ``g_s`` reaches ``e^(0.6·5) ≈ 20`` while ``M`` averages ≈ 0.18);
* optionally ``beta1`` (context weights of Eq. 2.1), ``beta3`` (skip cost of Eq. 2.5) — linear;
* optionally the context length ``n`` of Eq. 2.1 (``context``) and the candidate count ``K``
  (``candidates``) — integers, rounded from real genes;
* optionally ``wat``, the weight of the audio target (not in the thesis) — linear, from 0 (off).

Parameters not searched keep the value of a base :class:`Weights` (the speaker's ``speaker.json``).
Pure functions; no pymoo here.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.weights import Weights

DEFAULT_POPULATION = 16
"""Defaults of ``talkinghead optimize`` (here, so the command line parser need not import the optimiser)."""
DEFAULT_GENERATIONS = 10
DEFAULT_DATABASE_SENTENCES = 120
"""Database sentences added to the training set by default, each held out when selected for
(:func:`~talkinghead.optimize.training.database_sentences`). Differences between good weights are
small against their spread over sentences, so the choice needs many sentences: with few, the chosen
weights beat the speaker's on other sentences hardly more often than not. 120 still keeps the default
run (:data:`DEFAULT_POPULATION` × :data:`DEFAULT_GENERATIONS` evaluations) to a few minutes on two
cores (candidate lists reused, :meth:`~talkinghead.optimize.objectives.TrainingData.candidates`).
Chosen with ``benchmarks/optimize_grid.py`` (``--database-sentences``); figures in
benchmarks/RESULTS.md."""


@dataclass(frozen=True)
class Parameter:
    """One searched field of :class:`Weights`: its bounds (in its own units), scale and type."""

    name: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    def to_gene(self, value: float) -> float:
        """The gene of ``value``, clipped to the bounds."""
        v = min(max(float(value), self.low), self.high)
        return math.log10(v) if self.log else v

    def from_gene(self, gene: float) -> float | int:
        """The parameter value of a gene (clipped to the bounds; integers rounded)."""
        v = 10.0 ** float(gene) if self.log else float(gene)
        v = min(max(v, self.low), self.high)
        return round(v) if self.integer else v

    @property
    def gene_bounds(self) -> tuple[float, float]:
        if self.log:
            return math.log10(self.low), math.log10(self.high)
        return self.low, self.high


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter("wtc", 0.1, 10.0, log=True),
        Parameter("wcc", 0.1, 10.0, log=True),
        Parameter("wccf", 0.01, 10.0, log=True),
        Parameter("wccg", 1e-4, 1.0, log=True),
        Parameter("beta1", -1.5, 0.0),
        Parameter("beta3", 0.1, 1.5),
        Parameter("context", 1, 10, integer=True),
        Parameter("candidates", 10, 150, integer=True),
        Parameter("wat", 0.0, 2.0),
    )
}
"""Every parameter that can be searched, with its bounds."""

WEIGHTS_ONLY = ("wtc", "wcc", "wccf", "wccg")
"""The default search: the four weights of Eq. 2.6–2.7 (the thesis: "ten settings for each of the
four weights")."""


@dataclass(frozen=True)
class SearchSpace:
    """The searched parameters (in gene order) and the base weights for everything else."""

    parameters: tuple[Parameter, ...]
    base: Weights

    def __len__(self) -> int:
        return len(self.parameters)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parameters)

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.gene_bounds[0] for p in self.parameters], dtype=np.float64)

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.gene_bounds[1] for p in self.parameters], dtype=np.float64)

    def decode(self, x: Sequence[float] | np.ndarray) -> Weights:
        """The :class:`Weights` of one individual ``x`` (one gene per searched parameter)."""
        genes = np.asarray(x, dtype=np.float64).ravel()
        if genes.shape != (len(self),):
            raise InputError(f"an individual has {genes.size} genes; this search space has {len(self)}")
        values = {p.name: p.from_gene(g) for p, g in zip(self.parameters, genes, strict=True)}
        return dataclasses.replace(self.base, **values)

    def encode(self, weights: Weights, fps: float) -> np.ndarray:
        """The genes of ``weights`` (values outside the bounds are clipped; ``context=None`` is the
        frame-rate default ``n`` of :meth:`Weights.context_length`)."""
        out = []
        for p in self.parameters:
            value = weights.context_length(fps) if p.name == "context" else getattr(weights, p.name)
            out.append(p.to_gene(value))
        return np.array(out, dtype=np.float64)


def search_space(names: Sequence[str], base: Weights) -> SearchSpace:
    """A :class:`SearchSpace` over ``names`` (fields of :data:`PARAMETERS`, each at most once)."""
    names = [n.strip() for n in names if n.strip()]
    if not names:
        raise InputError(f"nothing to search: name at least one of {', '.join(PARAMETERS)}")
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise InputError(f"cannot search {unknown}: choose among {', '.join(PARAMETERS)}")
    if len(set(names)) != len(names):
        raise InputError(f"search parameters named twice: {', '.join(names)}")
    return SearchSpace(tuple(PARAMETERS[n] for n in names), base)
