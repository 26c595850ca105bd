from talkinghead.speech.timing import Segment, Timing

T = Timing(
    duration=1.0,
    words=(Segment("hi", 0.2, 0.6),),
    phones=(
        Segment("sil", 0.0, 0.2),
        Segment("h", 0.2, 0.3),
        Segment("ay", 0.3, 0.6),
        Segment("sil", 0.6, 1.0),
    ),
)


def test_phones_at_frames_samples_frame_centres():
    assert T.phones_at_frames(10) == ["sil", "sil", "h", "ay", "ay", "ay", "sil", "sil", "sil", "sil"]
    assert T.frame_count(25) == 25


def test_json_round_trip_and_frames():
    d = T.to_dict(fps=10)
    assert d["frames"][2] == "h"
    assert Timing.from_dict(d) == T


def test_textgrid_long_format_has_both_tiers_covering_the_duration():
    tg = T.to_textgrid()
    assert tg.startswith('File type = "ooTextFile"')
    assert 'name = "words"' in tg and 'name = "phones"' in tg
    # the words tier is filled with empty intervals around "hi"
    assert "intervals: size = 3" in tg and "intervals: size = 4" in tg


def test_concatenate_merges_silences_and_shifts():
    both = Timing.concatenate([T, T])
    assert both.duration == 2.0
    assert [w.start for w in both.words] == [0.2, 1.2]
    labels = both.phone_labels()
    assert labels == ["sil", "h", "ay", "sil", "h", "ay", "sil"]


def test_visible_closures_lengthen_stops_after_a_pause_only() -> None:
    from talkinghead.speech.edges import visible_closures

    t = Timing(
        2.0,
        (Segment("bin", 0.50, 0.80), Segment("at", 1.00, 1.30)),
        (Segment("sil", 0.0, 0.50), Segment("b", 0.50, 0.56), Segment("ih", 0.56, 0.70), Segment("n", 0.70, 0.80),
         Segment("sil", 0.80, 0.98), Segment("ae", 0.98, 1.20), Segment("t", 1.20, 1.30), Segment("sil", 1.30, 2.0)),
    )  # fmt: skip
    v = visible_closures(t, min_closure=0.12)
    assert [(p.label, round(p.start, 3), round(p.end, 3)) for p in v.phones[:3]] == [
        ("sil", 0.0, 0.44), ("b", 0.44, 0.56), ("ih", 0.56, 0.70)]  # fmt: skip
    assert v.phones[5:] == t.phones[5:]  # a stop after a vowel keeps its timing
    assert v.words == t.words and v.duration == t.duration
    short_pause = Timing(0.3, (), (Segment("sil", 0.0, 0.05), Segment("p", 0.05, 0.1), Segment("aa", 0.1, 0.3)))
    w = visible_closures(short_pause, min_closure=0.12)
    assert [p.label for p in w.phones] == ["p", "aa"] and w.phones[0].start == 0.0  # never before the pause
