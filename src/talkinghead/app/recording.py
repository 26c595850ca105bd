"""``studio``: the recording session of one's own speaker: the plan, its coverage, the recording page."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from talkinghead.studio.corpus import coverage
from talkinghead.studio.coverage import Coverage, report
from talkinghead.studio.plan import (
    DEFAULT_SENTENCES,
    make_plan,
    plan_coverage,
    plan_minutes,
    read_plan,
    write_plan,
)
from talkinghead.studio.record import serve


@dataclass(frozen=True)
class PlanSummary:
    path: Path
    takes: int
    sentences: int
    minutes: float
    coverage: dict


def plan_session(output: str | Path, sentences: int | None = None, conversation: bool = True) -> PlanSummary:
    """The thesis' recording protocol for ``sentences`` corpus sentences (default 150), written as a manifest."""
    n = DEFAULT_SENTENCES if sentences is None else sentences
    takes = make_plan(n, conversation=conversation)
    path = write_plan(takes, output)
    return PlanSummary(path, len(takes), n, plan_minutes(takes), plan_coverage(takes).to_dict())


def session_coverage(plan: str | Path | None = None) -> Coverage:
    """Phones and viseme pairs covered by a plan (default: the whole corpus)."""
    return plan_coverage(read_plan(plan)) if plan else coverage()


def coverage_text(cov: Coverage) -> str:
    """The coverage as the readable report ``studio coverage`` prints."""
    return report(cov)


def record(plan: str | Path, output: str | Path, *, host: str, port: int, open_browser: bool,
           log: Callable[[str], None]) -> None:  # fmt: skip
    """Serve the browser page that records ``plan``'s takes into the session folder ``output``."""
    serve(plan, output, host=host, port=port, open_browser=open_browser, log=log)
