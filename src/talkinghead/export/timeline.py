"""The ``say --timeline`` report: which database frame every output frame shows, and why.

Per output frame the selected database row (its utterance and recorded frame), its target cost and
its shape correction (the inner lip height shown before and after, view pixels, when reshaped);
the segments of consecutive recorded frames; every junction with its visual, skip and
concatenation cost (Eq. 2.3–2.5); the path's cost terms (Eq. 2.6–2.7). A video synthesized in
parts (long texts) gets one report: :class:`TimelineBuilder` takes the parts one by one, so only
the report, never the parts' audio or images, stays in memory.
"""

from __future__ import annotations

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

    def add(self, plan: Any) -> None:
        """Append the next part (a :class:`~talkinghead.synthesis.pipeline.Plan`)."""
        sel = plan.selection
        f = self.speaker.frames
        start = len(self.frames)
        for i, row in enumerate(sel.rows.tolist()):
            k = start + i
            self.frames.append(
                {
                    "frame": k,
                    "time": round(k / self.fps, 4),
                    "phone": plan.phones[i],
                    "expression": plan.expression[i],
                    "row": row,
                    "utterance": str(f.utterance[row]),
                    "source_frame": int(f.frame[row]),
                    "target_cost": round(float(sel.target_cost[i]), 5),
                    **_shape_entry(plan.shape, i),
                }
            )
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
        for key, value in (("c1", sel.c1), ("c2", sel.c2), ("c3", sel.c3), ("total", sel.cost)):
            self.costs[key] += float(value)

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
        }


def _shape_entry(shape: Any, i: int) -> dict[str, Any]:
    """The shape correction of output frame ``i`` of a part (none when it was shown as selected)."""
    if shape is None or not shape.corrected[i]:
        return {}
    before, after = shape.inner[i]
    return {"reshaped_inner_height": [round(float(before), 2), round(float(after), 2)]}
