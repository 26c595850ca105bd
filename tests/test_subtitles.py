"""Subtitles as transcripts: SubRip and WebVTT read into cues, their markup and non-speech removed."""

from __future__ import annotations

import pytest

from talkinghead.analysis.subtitles import (
    Cue,
    decode,
    parse_srt,
    parse_vtt,
    read_subtitles,
    spoken_text,
    transcript,
)
from talkinghead.errors import InputError

SRT = """1
00:00:01,000 --> 00:00:02,500
<i>Hello</i> there,
how are you?

2
00:00:03,000 --> 00:00:04,250
- I'm fine.
- Good.

3
00:01:02,5 --> 01:00:00,000 X1:100 X2:600 Y1:10 Y2:50
{\\an8}<font color="#ffff00">Tom &amp; Jerry</font>
"""


def test_srt_cues_times_and_multi_line_text():
    cues = parse_srt(SRT)
    assert cues == (
        Cue(1.0, 2.5, "Hello there,\nhow are you?"),
        Cue(3.0, 4.25, "I'm fine.\nGood."),
        Cue(62.5, 3600.0, "Tom & Jerry"),
    )
    assert transcript(cues) == "Hello there, how are you? I'm fine. Good. Tom & Jerry"


def test_srt_with_bom_and_crlf_reads_as_without():
    assert parse_srt("\ufeff" + SRT.replace("\n", "\r\n")) == parse_srt(SRT)


def test_srt_bytes_in_other_encodings(tmp_path):
    utf16 = tmp_path / "a.srt"
    utf16.write_bytes(SRT.encode("utf-16"))
    latin = tmp_path / "b.srt"
    latin.write_bytes("1\n00:00:01,000 --> 00:00:02,000\nCaf\xe9 cr\xe8me\n".encode("cp1252"))
    assert read_subtitles(utf16) == parse_srt(SRT)
    assert [c.text for c in read_subtitles(latin)] == ["Café crème"]
    assert decode("\ufeffWEBVTT".encode()) == "WEBVTT"


def test_srt_cues_without_blank_lines_between_them_and_out_of_order():
    text = "2\n00:00:05,000 --> 00:00:06,000\nsecond\n1\n00:00:01,000 --> 00:00:02,000\nfirst\n"
    assert parse_srt(text) == (Cue(1.0, 2.0, "first"), Cue(5.0, 6.0, "second"))


VTT = """WEBVTT - with a title
Kind: captions
Language: en

STYLE
::cue(v[voice="Esme"]) { color: cyan }

REGION
id:bill width:40%

NOTE a comment
that spans lines

intro
00:01.000 --> 00:02.500 align:start position:10% line:0
<v Esme>We are in <00:00:01.800><c.yellow>New York</c></v>

00:00:02.500 --> 00:00:04.000
<v.loud Mary>Yes, we are&nbsp;here.</v>

00:04.000 --> 00:05.000
[applause]
"""


def test_vtt_header_blocks_identifiers_settings_and_voices():
    cues = parse_vtt(VTT)
    assert cues == (Cue(1.0, 2.5, "We are in New York"), Cue(2.5, 4.0, "Yes, we are here."))
    assert transcript(cues, start=2.0, end=3.0) == "We are in New York Yes, we are here."
    assert transcript(cues, start=2.5) == "Yes, we are here."
    assert transcript(cues, end=1.0) == ""


def test_vtt_rolling_captions_say_each_line_once():
    # YouTube's automatic captions: each cue repeats the line before it, then adds one
    text = """WEBVTT

00:00:00.000 --> 00:00:02.000
so this is how it began

00:00:02.000 --> 00:00:02.010
so this is how it began

00:00:02.010 --> 00:00:04.000
so this is how it began
<00:00:02.100><c>and</c><00:00:02.400><c> then</c> no

00:00:04.000 --> 00:00:05.000
no
"""
    assert transcript(parse_vtt(text)) == "so this is how it began and then no no"


@pytest.mark.parametrize(
    ("line", "spoken"),
    [
        ("<b>Bold</b> and <u>under</u>", "Bold and under"),
        ("{\\an8}{\\i1}Top{\\i0}", "Top"),
        ("[MUSIC PLAYING] Hello (laughs) there", "Hello there"),
        ("♪ Happy birthday to you ♪", ""),
        ("♪ Oh, well", "Oh, well"),
        ("-Hi. -Hello. - How are you?", "Hi. Hello. How are you?"),
        ("JOHN: Wait for me!", "Wait for me!"),
        (">> REPORTER 2: Tonight, [inaudible].", "Tonight."),
        ("It's &lt;fine&gt; &#8212; really", "It's <fine> really"),  # a dash between words is a pause
        ("a well-known test at -5 degrees", "a well-known test at -5 degrees"),
        ("<ruby>東京<rt>とうきょう</rt></ruby> and so...", "東京 and so..."),
    ],
)
def test_spoken_text_keeps_only_the_words(line, spoken):
    assert spoken_text(line) == spoken


@pytest.mark.parametrize(
    ("parse", "text", "needle"),
    [
        (parse_srt, "1\n00:00:01 --> 00:00:02\nhi\n", r"x:2: expected a time line like '00:00:01,000 --> "),
        (
            parse_srt,
            "1\n00:00:03,000 --> 00:00:02,000\nhi\n",
            r"x:2: the cue ends \(2.000 s\) before it starts",
        ),
        (
            parse_srt,
            "1\n00:00:01,000 --> 00:00:02,000\nhi\n\nhello\n",
            r"x:5: expected a time line .* got 'hello'",
        ),
        (parse_srt, "1\n00:00:75,000 --> 00:00:76,000\nhi\n", "x:2: minutes and seconds run from 00 to 59"),
        (parse_srt, "1\n00:00:01,000 --> 00:00:02,000\n[music]\n", "x: holds no spoken text"),
        (parse_srt, "", "x: holds no spoken text"),
        (parse_vtt, "00:01.000 --> 00:02.000\nhi\n", "x:1: a WebVTT file begins with the line 'WEBVTT'"),
        (
            parse_vtt,
            "WEBVTT\n\nid\n00:01.000 -> 00:02.000\nhi\n",
            r"x:3: expected a time line like '00:01.000 --> ",
        ),
    ],
)
def test_malformed_subtitles_name_the_line_and_what_to_do(parse, text, needle):
    with pytest.raises(InputError, match=needle) as err:
        parse(text, "x")
    assert "; " in str(err.value)  # followed by what to do


def test_a_subtitle_file_of_another_kind_is_refused(tmp_path):
    p = tmp_path / "a.ass"
    p.write_text("[Script Info]\n")
    with pytest.raises(InputError, match=r"a\.ass: not a subtitle file; give SubRip \(\.srt\) or WebVTT"):
        read_subtitles(p)
