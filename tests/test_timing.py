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


def test_a_closure_between_two_frame_centres_keeps_a_frame():
    # at 25 fps the frame centres are 0.94 s (frame 23) and 0.98 s (frame 24); an m of 36 ms between
    # them takes frame 24, the frame of its middle (0.96 s); sampled plainly it would vanish
    def timing(m_start: float, m_length: float) -> Timing:
        m_end = m_start + m_length
        return Timing(
            duration=1.2,
            phones=(
                Segment("ae", 0.0, m_start),
                Segment("m", m_start, m_end),
                Segment("dh", m_end, m_end + 0.1),
                Segment("sil", m_end + 0.1, 1.2),
            ),
        )

    assert timing(0.929, 0.046).phones_at_frames(25)[22:25] == ["ae", "m", "dh"]
    between = timing(0.942, 0.036).phones_at_frames(25)
    assert between.count("m") == 1 and between[24] == "m" and between[23] == "ae"
    # other short phones are sampled as before: an ah between two centres is skipped
    short = Timing(
        1.0, phones=(Segment("sil", 0.0, 0.942), Segment("ah", 0.942, 0.978), Segment("sil", 0.978, 1.0))
    )
    assert "ah" not in short.phones_at_frames(25)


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
