"""The ``say --timeline`` report: which database frame every output frame shows, and why.

Per output frame the selected database row (its utterance and recorded frame), the expression it shows
and the one its tags ask for, its target cost and its shape correction (the inner lip height shown before and after, view pixels, when reshaped);
the segments of consecutive recorded frames; every junction with its visual, skip and
concatenation cost (Eq. 2.3–2.5); every change of expression with its window and the junction it
switched at (sec. 3.3); the path's cost terms (Eq. 2.6–2.7). On a moving background, per
frame the head-motion window and recorded background frame it shows (or the join it is morphed in,
with its ``α``), and every join with its length, pose step, local consistency error and PSNR on the
face (Eq. 4.22, 4.25). A video synthesized in
parts (long texts) gets one report: :class:`TimelineBuilder` takes the parts one by one, so only
the report, never the parts' audio or images, stays in memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from talkinghead.database.store import Speaker


class TimelineBuilder:
    """Collects the timeline of a video made of consecutive plans (one or more parts)."""

    def __init__(self, speaker: Speaker, fps: float) -> None:
        self.speaker = speaker
        self.fps = float(fps)
        self.frames: list[dict[str, Any]] = []
        self.segments: list[list[int]] = []
        self.junctions: list[dict[str, Any]] = []
        self.costs = {"c1": 0.0, "c2": 0.0, "c3": 0.0, "total": 0.0}
        self.windows: list[dict[str, Any]] = []
        self.transitions: list[dict[str, Any]] = []
        self.switches: list[dict[str, Any]] = []
        self._last: tuple[str, str] | None = None  # the last part's last frame: expression tagged, shown

    def add(self, plan: Any, joins: Sequence[Any] = ()) -> None:
        """Append the next part (a :class:`~talkinghead.synthesis.pipeline.Plan`) and the quality of its
        head-motion joins as rendered (:class:`~talkinghead.synthesis.backdrop.JoinQuality`)."""
        sel = plan.selection
        f = self.speaker.frames
        start = len(self.frames)
        backdrop = plan.backdrop
        for i, row in enumerate(sel.rows.tolist()):
            k = start + i
            self.frames.append(
                {
                    "frame": k,
                    "time": round(k / self.fps, 4),
                    "phone": plan.phones[i],
                    "expression": str(f.expression[row]),
                    "tagged_expression": plan.expression[i],
                    "row": row,
                    "utterance": str(f.utterance[row]),
                    "source_frame": int(f.frame[row]),
                    "target_cost": round(float(sel.target_cost[i]), 5),
                    **_shape_entry(plan.shape, i),
                    **({} if backdrop is None else {"background": backdrop.describe(i, len(self.windows))}),
                }
            )
        if backdrop is not None:
            self._add_motion(backdrop, joins, start)
        self.segments += [[int(a) + start, int(b) + start] for a, b in sel.segments.tolist()]  # [start, stop)
        self.junctions += [
            {
                "after_frame": start + int(i),
                "visual": round(float(sel.visual[i]), 5),
                "skip": round(float(sel.skip[i]), 5),
                "concatenation": round(float(sel.concatenation[i]), 5),
            }
            for i in range(len(sel.rows) - 1)
            if sel.skip[i] > 0 or sel.visual[i] > 0
        ]
        self._add_switches(sel, start)
        for key, value in (("c1", sel.c1), ("c2", sel.c2), ("c3", sel.c3), ("total", sel.cost)):
            self.costs[key] += float(value)

    def _add_switches(self, sel: Any, start: int) -> None:
        """Every change of expression of a part's mouths: where the tags change, the window the switch
        could land in, and each junction where the mouths switched for it with its costs (Eq. 2.3,
        Eq. 3.1–3.2; two for a change through neutral). A change where two parts of a long text meet
        (a sentence boundary) switches at the part's first frame (``between_parts``)."""
        stages = sel.stages
        if stages is None or sel.stage is None:
            return
        names = stages.names
        first = (names[stages.tagged[0]], names[sel.stage[0]])
        if self._last is not None and self._last[0] != first[0]:  # a change where two parts meet: a cut
            self.switches.append({"tag_frame": start, "window": [start, start], "from": self._last[0], "to": first[0],
                                  "switched": [{"frame": start, "from": self._last[1], "to": first[1],
                                                "between_parts": True}]})  # fmt: skip
        self._last = names[stages.tagged[-1]], names[sel.stage[-1]]
        for tag_at, (a, c) in zip(stages.boundaries, stages.windows, strict=True):
            before, after = int(stages.tagged[tag_at - 1]), int(stages.tagged[tag_at])
            landed = [int(t) for t in sel.switches.tolist() if before <= sel.stage[t - 1] < after]
            self.switches.append({
                "tag_frame": start + tag_at, "window": [start + a, start + c],
                "from": stages.names[before], "to": stages.names[after],
                "switched": [{"frame": start + t, "from": stages.names[sel.stage[t - 1]], "to": stages.names[sel.stage[t]],
                              "concatenation": round(float(sel.concatenation[t - 1]), 5),
                              "switching": round(float(sel.switching[t - 1]), 5)} for t in landed],
            })  # fmt: skip

    def _add_motion(self, backdrop: Any, joins: Sequence[Any], start: int) -> None:
        """The windows and joins of a part's moving background, output frames counted from ``start``."""
        offset = len(self.windows)
        for k, (w, tag, at) in enumerate(zip(backdrop.windows, backdrop.tags, backdrop.starts, strict=True)):
            self.windows.append({"window": offset + k, "first_frame": start + at, "frames": w.frames, "tag": tag,
                                 "pattern": w.pattern, "utterance": w.utterance, "background_frame": w.first})  # fmt: skip
        quality = {q.at: q for q in joins}
        for j in backdrop.joins:
            if j is None or j.frames == 0:
                continue
            q = quality.get(j.at)
            self.transitions.append({
                "first_frame": start + j.at, "frames": j.frames, "lead": j.lead, "pose_step": round(j.pose_step, 3),
                "schedule": backdrop.schedule,
                "lce_px": None if q is None else round(q.lce, 4),
                "psnr_db": None if q is None else round(q.psnr, 3),
            })  # fmt: skip

    def report(self) -> dict[str, Any]:
        """The JSON-ready timeline of all parts added so far."""
        lengths = [b - a for a, b in self.segments]  # [start, stop) output frames
        return {
            "fps": self.fps,
            "frames": self.frames,
            "segments": self.segments,
            "junctions": self.junctions,
            "costs": self.costs,
            "mean_segment_length": sum(lengths) / len(lengths) if lengths else 0.0,
            "expression_switches": self.switches,
            **({"head_motion": {"windows": self.windows, "transitions": self.transitions}} if self.windows else {}),
        }


def _shape_entry(shape: Any, i: int) -> dict[str, Any]:
    """The shape correction of output frame ``i`` of a part (none when it was shown as selected)."""
    if shape is None or not shape.corrected[i]:
        return {}
    before, after = shape.inner[i]
    return {"reshaped_inner_height": [round(float(before), 2), round(float(after), 2)]}
