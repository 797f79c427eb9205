"""Layouts real tools write that were read wrongly or refused without saying why: Google without word times and
with channels, Vosk with alternatives and on silence, transformers' pipeline chunks, aeneas, MFA's CSV, ELAN
exports, YouTube's one-word caption lines, phrases in tables and in Chinese, plain text, and XML."""

from __future__ import annotations

import json

import pytest

from app.errors import InvalidTranscript
from app.speech.timed_words import is_phrase
from app.speech.transcripts import Transcript, parse_transcript
from tests.speech.conftest import textgrid_text

EXPECTED = [("hello", 0.3, 0.756), ("and", 0.817, 1.182), ("welcome", 1.242, 1.793)]


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


def google_words(channel: int | None = None, timed: bool = True) -> dict[str, object]:
    words = [{"word": w, **({"startTime": f"{s}s", "endTime": f"{e}s"} if timed else {}), "confidence": 0.9}
             for w, s, e in EXPECTED]
    result: dict[str, object] = {"alternatives": [{"transcript": "hello and welcome", "words": words}]}
    return result | ({"channelTag": channel} if channel is not None else {})


def test_google_words_without_any_time_are_refused_not_put_at_zero() -> None:
    with pytest.raises(InvalidTranscript, match="enableWordTimeOffsets"):
        parse_transcript(json.dumps({"results": [google_words(timed=False)]}), duration=2.0)
    first_at_zero = {"results": [{"alternatives": [{"words": [{"word": "so", "endTime": "0.2s"}]}]}]}
    assert spans(parse_transcript(json.dumps(first_at_zero), duration=2.0)) == [("so", 0.0, 0.2)]  # protobuf's 0


def test_google_channels_are_read_from_the_one_with_most_words() -> None:
    quiet = {"alternatives": [{"words": [{"word": "mm", "startTime": "0.4s", "endTime": "0.6s"}]}], "channelTag": 2}
    transcript = parse_transcript(json.dumps({"results": [google_words(1), quiet]}), duration=2.0)
    assert spans(transcript) == EXPECTED
    assert transcript.skipped == ("2 channels found: words were read from channel 1, the one with the most words",)


def test_vosk_alternatives_silence_and_text_alone() -> None:
    result = [{"word": w, "start": s, "end": e, "conf": 1.0} for w, s, e in EXPECTED]
    best = {"alternatives": [{"confidence": 300.1, "result": result, "text": "hello and welcome"},
                             {"confidence": 290.0, "result": result[:1], "text": "hello"}]}
    for doc in (best, [best, {"text": ""}]):
        transcript = parse_transcript(json.dumps(doc), duration=2.0)
        assert transcript.format == "vosk-json" and spans(transcript) == EXPECTED
    silence = parse_transcript(json.dumps({"text": ""}), duration=2.0)
    assert (silence.format, silence.words, silence.skipped) == ("vosk-json", (), ())
    assert parse_transcript(json.dumps([{"text": ""}, {"text": ""}]), duration=2.0).words == ()
    with pytest.raises(InvalidTranscript, match=r"only text, no word times.*SetWords\(True\)"):
        parse_transcript(json.dumps({"text": "hello and welcome"}), duration=2.0)


def test_transformers_pipeline_chunks() -> None:
    chunks = [{"text": f" {w}", "timestamp": [s, e]} for w, s, e in EXPECTED]
    doc = {"text": " hello and welcome", "chunks": [*chunks, {"text": " again", "timestamp": [1.8, None]}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "transformers-chunks" and spans(transcript) == EXPECTED
    assert transcript.skipped == ('"again" (chunk 3) has no end time and was skipped',)
    phrases = {"chunks": [{"text": " hello and welcome", "timestamp": [0.3, 1.8]}]}  # return_timestamps=True
    with pytest.raises(InvalidTranscript, match='return_timestamps="word"'):
        parse_transcript(json.dumps(phrases), duration=2.0)


def test_aeneas_sync_map_and_its_tsv_of_ids() -> None:
    fragments = [{"begin": f"{s:.3f}", "end": f"{e:.3f}", "id": f"f{i:06d}", "language": "eng", "lines": [w],
                  "children": []} for i, (w, s, e) in enumerate(EXPECTED)]
    transcript = parse_transcript(json.dumps({"fragments": fragments}), duration=2.0)
    assert transcript.format == "aeneas-json" and spans(transcript) == EXPECTED
    with pytest.raises(InvalidTranscript, match="aeneas's fragment ids"):
        parse_transcript("".join(f"{s:.3f}\t{e:.3f}\tf{i:06d}\n" for i, (_, s, e) in enumerate(EXPECTED)))
    sentences = [{"begin": "0.300", "end": "1.793", "lines": ["hello and welcome"]}]
    with pytest.raises(InvalidTranscript, match="times phrases"):
        parse_transcript(json.dumps({"fragments": sentences}), duration=2.0)
    multilevel = [{**sentences[0], "children": [{**sentences[0], "children": fragments}]}]  # paragraph > sentence > word
    assert spans(parse_transcript(json.dumps({"fragments": multilevel}), duration=2.0)) == EXPECTED


def test_mfa_csv_reads_the_words_of_the_speaker_with_most() -> None:
    rows = [f"{s},{e},{w},words,anna" for w, s, e in EXPECTED] + ["0.3,0.4,HH,phones,anna", "1.9,1.95,oh,words,ben",
                                                                   "1.8,1.9,,words,anna"]
    transcript = parse_transcript("Begin,End,Label,Type,Speaker\r\n" + "\r\n".join(rows) + "\r\n", duration=2.0)
    assert transcript.format == "mfa-csv" and spans(transcript) == EXPECTED
    assert transcript.skipped == ("2 speakers found: words were read from speaker anna, the one with the most words",)
    for header in ("Begin,End,Labels,Type", "Be gin,End,Label"):  # near misses: a 422, not a KeyError
        with pytest.raises(InvalidTranscript, match="not in a known format"):
            parse_transcript(f"{header}\n0.3,0.7,hello,words\n")
    with pytest.raises(InvalidTranscript, match="fewer than its header"):
        parse_transcript("Begin,End,Label,Type\n0.3,0.7\n")


@pytest.mark.parametrize("line", ["words\t{s}\t{e}\t0.456\t{w}", "words\t\t{s}\t{e}\t{w}", "words\t{s}\t{e}\t{w}",
                                  "words\tAnna\t{s}\t{e}\t0.456\t{w}"])  # with a participant: not a CTM either
def test_elan_tab_delimited_exports_are_refused_with_the_export_that_reads(line: str) -> None:
    text = "".join(line.format(w=w, s=s, e=e) + "\n" for w, s, e in EXPECTED)
    with pytest.raises(InvalidTranscript, match="ELAN's tab-delimited export"):
        parse_transcript(text, duration=2.0)


def test_elan_eaf_and_other_xml_say_what_to_send() -> None:
    eaf = '<?xml version="1.0" encoding="UTF-8"?>\n<ANNOTATION_DOCUMENT FORMAT="3.0"><HEADER/></ANNOTATION_DOCUMENT>'
    with pytest.raises(InvalidTranscript, match=r"ELAN \.eaf file; export its word tier"):
        parse_transcript(eaf)
    with pytest.raises(InvalidTranscript, match="is XML"):
        parse_transcript("<transcript><w t='0.3'>hello</w></transcript>")


def test_a_youtube_caption_line_of_one_word_is_read() -> None:
    vtt = """WEBVTT
Kind: captions
Language: en

00:00:00.300 --> 00:00:02.190 align:start position:0%
 
hello<00:00:00.817><c> and</c><00:00:01.242><c> welcome</c>

00:00:02.190 --> 00:00:02.200 align:start position:0%
hello and welcome
 

00:00:02.200 --> 00:00:03.700 align:start position:0%
hello and welcome
speaking

00:00:03.700 --> 00:00:03.710 align:start position:0%
speaking
 
"""
    transcript = parse_transcript(vtt, duration=4.0)
    assert [w.word for w in transcript.words] == ["hello", "and", "welcome", "speaking"]
    assert spans(transcript)[-1] == ("speaking", 2.2, 3.7)
    assert "2 cues without word times (repeats of a line shown before) were skipped" in transcript.skipped


def test_phrases_in_tables_and_chinese_subtitles_are_refused() -> None:
    with pytest.raises(InvalidTranscript, match=r'time whole phrases \("hello and welcome"\)'):
        parse_transcript("0.300000\t2.000000\thello and welcome\n2.200000\t7.245000\tthis service moves its hands\n")
    srt = "1\n00:00:00,300 --> 00:00:03,500\n大家好欢迎收看今天的节目\n\n2\n00:00:03,600 --> 00:00:07,000\n我们今天来聊一聊手势生成\n"
    with pytest.raises(InvalidTranscript, match="time whole phrases"):
        parse_transcript(srt, duration=8.0)
    words = parse_transcript("0.3\t0.6\t你好\n0.6\t1.2\t欢迎\n1.2\t1.9\tコンピューター\n", duration=2.0)
    assert [w.word for w in words.words] == ["你好", "欢迎", "コンピューター"]  # words of a few characters are words
    assert is_phrase("hello world") and is_phrase("大家好欢迎收看今天的节目") and is_phrase("今日はいい天気ですね")
    assert not is_phrase("インターネット") and not is_phrase("コミュニケーション")  # katakana loanwords run long
    one_long_word = "1\n00:00:00,300 --> 00:00:01,200\nコミュニケーション\n\n2\n00:00:01,200 --> 00:00:01,600\nです\n"
    assert [w.word for w in parse_transcript(one_long_word, duration=2.0).words] == ["コミュニケーション", "です"]


def test_the_word_tier_without_words_says_so() -> None:
    grid = textgrid_text(("words", [(0.0, 2.0, "")]), ("phones", [(0.0, 2.0, "sil")]))
    transcript = parse_transcript(grid, duration=2.0)
    assert transcript.words == () and 'tier "words" holds no word, so the motion follows the audio alone' in transcript.skipped


def test_notes_are_bounded_however_many_words_were_skipped() -> None:
    """A note per skipped word of a 2-MB transcript made a reply larger than the upload."""
    words = [{"word": f"w{i}" + "x" * 1000, "case": "not-found-in-audio"} for i in range(1000)]
    words.append({"word": "hello", "case": "success", "start": 0.3, "end": 0.7})
    transcript = parse_transcript(json.dumps({"transcript": "...", "words": words}), duration=2.0)
    assert [w.word for w in transcript.words] == ["hello"]
    assert len(transcript.skipped) == 21 and transcript.skipped[-1] == "and 980 more notes like these"
    assert all(len(note) <= 300 for note in transcript.skipped)


def test_youtube_captions_skip_music_keep_a_word_said_twice_and_drop_speaker_marks() -> None:
    vtt = """WEBVTT
Kind: captions
Language: en

00:00:00.300 --> 00:00:01.000 align:start position:0%
 
[Music]

00:00:01.000 --> 00:00:02.000 align:start position:0%
[Music]
yeah

00:00:02.000 --> 00:00:03.000 align:start position:0%
yeah
yeah

00:00:03.000 --> 00:00:04.000 align:start position:0%
yeah
&gt;&gt; so<00:00:03.400><c> we</c><00:00:03.700><c> go</c>
"""
    transcript = parse_transcript(vtt, duration=4.0)
    assert spans(transcript) == [("yeah", 1.0, 2.0), ("yeah", 2.0, 3.0), ("so", 3.0, 3.4), ("we", 3.4, 3.7),
                                 ("go", 3.7, 4.0)]
    assert "1 cues describing sound, not speech (♪, [Music], (applause)), were skipped" in transcript.skipped


def test_lines_that_start_with_whole_numbers_are_times_not_plain_text() -> None:
    assert spans(parse_transcript("0 1 so\n1 2 there\n", duration=2.0)) == [("so", 0.0, 1.0), ("there", 1.0, 2.0)]
    with pytest.raises(InvalidTranscript, match="look like milliseconds"):
        parse_transcript("500 900 hello\n1000 1400 there\n", duration=2.0)


def test_long_tier_names_are_told_apart_by_their_whole_name() -> None:
    """Names cut before the word tier was chosen lost their "- words" ending: the phones were read as words."""
    speaker = "interview_2023_11_participant_017_left"
    grid = textgrid_text((f"{speaker} - phones", [(0.0, 0.5, "HH"), (0.5, 1.0, "AH0")]),
                         (f"{speaker} - words", [(0.0, 1.0, "hello")]))
    transcript = parse_transcript(grid, duration=2.0)
    assert [w.word for w in transcript.words] == ["hello"]
    assert transcript.skipped[0].startswith('tier "interview_2023_11_pa…') and "- phones\" was ignored" in transcript.skipped[0]


def test_malformed_new_layouts_are_422s_not_500s_nor_wrong_200s() -> None:
    from app.errors import OverLimit

    for text, said in (("Begin,End,Label,Type\n0.3,0.7," + "x" * 140_000 + ",words\n", "does not parse"),
                       ('Begin,End,Label,Type\n0.3,0.7,"hello,words\n' + "0.8,0.9,a,words\n" * 12_000, "does not parse"),
                       ("Begin,End,Label,Type\n0.3,0.9,hello big world,words\n1.0,1.5,and so on,words\n", "times phrases"),
                       (json.dumps({"fragments": [{"begin": "0.3", "end": "0.7", "lines": "hello"}]}), '"lines": \'hello\'')):
        with pytest.raises(InvalidTranscript, match=said):
            parse_transcript(text, duration=2.0)
    blank_lines = {"fragments": [{"begin": "0.3", "end": "0.7", "lines": ["", "hello", " "]}]}
    assert spans(parse_transcript(json.dumps(blank_lines), duration=2.0)) == [("hello", 0.3, 0.7)]
    no_start = {"chunks": [{"text": " hi", "timestamp": [None, 0.5]}, {"text": " yes", "timestamp": [0.6, 0.9]}]}
    assert parse_transcript(json.dumps(no_start), duration=2.0).skipped == ('"hi" (chunk 0) has no start time and was skipped',)
    with pytest.raises(OverLimit, match="lines, more than 40 for each"):
        parse_transcript("0\t0.1\tw\n" * 300, max_words=5)  # counted before any reader runs


def test_a_stray_inline_time_makes_no_karaoke_and_inline_times_stay_in_their_cue() -> None:
    cues = "".join(f"00:00:0{i}.000 --> 00:00:0{i}.900\nsay this phrase {i}\n\n" for i in range(5))
    with pytest.raises(InvalidTranscript, match="time whole phrases"):
        parse_transcript("WEBVTT\n\nNOTE made at <00:00:00.000>\n\n" + cues, duration=6.0)
    karaoke = "WEBVTT\n\n00:00:01.000 --> 00:00:02.000\n \nso<00:00:09.000><c> far</c>\n"
    assert spans(parse_transcript(karaoke, duration=3.0)) == [("so", 1.0, 2.0), ("far", 2.0, 2.0)]
