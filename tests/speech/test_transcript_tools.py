"""Transcripts as outside tools write them: cloud ASR JSON, Whisper variants, TSV quirks, subtitles, bad JSON."""

from __future__ import annotations

import json

import pytest

from app.errors import InvalidTranscript
from app.speech.transcripts import Transcript, parse_transcript

EXPECTED = [("Hello", 0.1, 0.45), ("world", 0.5, 0.9), ("again", 1.2, 1.6)]


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


def test_aws_transcribe_skips_punctuation() -> None:
    def item(word: str, start: str, end: str) -> dict[str, object]:
        return {"start_time": start, "end_time": end, "type": "pronunciation",
                "alternatives": [{"confidence": "0.99", "content": word}]}

    punct = {"type": "punctuation", "alternatives": [{"confidence": "0.0", "content": ","}]}
    doc = {"jobName": "j", "status": "COMPLETED", "results": {"transcripts": [{"transcript": "Hello world, again"}],
           "items": [item("Hello", "0.1", "0.45"), item("world", "0.5", "0.9"), punct, item("again", "1.2", "1.6")]}}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "aws-transcribe-json" and spans(transcript) == EXPECTED


def test_revai_reads_text_elements_of_every_monologue() -> None:
    doc = {"monologues": [
        {"speaker": 0, "elements": [{"type": "text", "value": "Hello", "ts": 0.1, "end_ts": 0.45},
                                    {"type": "punct", "value": " "}, {"type": "text", "value": "world", "ts": 0.5, "end_ts": 0.9}]},
        {"speaker": 1, "elements": [{"type": "text", "value": "again", "ts": 1.2, "end_ts": 1.6}, {"type": "punct", "value": "."}]}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "revai-json" and spans(transcript) == EXPECTED


def test_deepgram_prefers_punctuated_words() -> None:
    words = [{"word": w.lower(), "punctuated_word": w, "start": a, "end": b} for w, a, b in EXPECTED]
    doc = {"metadata": {}, "results": {"channels": [{"alternatives": [{"transcript": "", "words": words}]}]}}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "deepgram-json" and spans(transcript) == EXPECTED


def test_assemblyai_times_are_milliseconds() -> None:
    doc = {"id": "x", "status": "completed",
           "words": [{"text": w, "start": round(a * 1000), "end": round(b * 1000), "confidence": 0.9} for w, a, b in EXPECTED]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "assemblyai-json" and spans(transcript) == EXPECTED


def test_openai_verbose_json_top_level_words_beside_segments_without_words() -> None:
    doc = {"task": "transcribe", "duration": 2.0, "text": "Hello world again",
           "words": [{"word": w, "start": a, "end": b} for w, a, b in EXPECTED],
           "segments": [{"id": 0, "start": 0.0, "end": 1.6, "text": " Hello world again", "tokens": [1]}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "whisper-json" and spans(transcript) == EXPECTED


def test_openai_segments_only_says_how_to_get_word_times() -> None:
    doc = {"text": "hi", "segments": [{"id": 0, "start": 0.0, "end": 1.0, "text": "hi"}]}
    with pytest.raises(InvalidTranscript, match='timestamp_granularities=\\["word"\\]'):
        parse_transcript(json.dumps(doc))


def test_tsv_extra_columns_and_trailing_tab_keep_the_word() -> None:
    text = "".join(f"{a}\t{b}\t{w}\tspeaker1\n" for w, a, b in EXPECTED) + "2.0\t2.1\tend\t\n"
    transcript = parse_transcript(text, duration=3.0)
    assert spans(transcript) == [*EXPECTED, ("end", 2.0, 2.1)]
    assert "4 columns" in transcript.skipped[0]


def test_tsv_decimal_comma_is_refused_not_read_as_a_header() -> None:
    with pytest.raises(InvalidTranscript, match="decimal comma"):
        parse_transcript("0,1\t0,45\thello\n")


def test_tsv_header_with_digits_in_first_line_is_not_silently_skipped() -> None:
    with pytest.raises(InvalidTranscript, match="Line 1 .* does not start with two times"):
        parse_transcript("1O.5\t11\thello\n")


def test_srt_with_one_word_per_cue_is_read() -> None:
    cues = "".join(f"{i}\n00:00:0{int(a)},{round(a % 1 * 1000):03d} --> 00:00:0{int(b)},{round(b % 1 * 1000):03d}\n{w}\n\n"
                   for i, (w, a, b) in enumerate(EXPECTED, 1))
    transcript = parse_transcript(("\ufeff" + cues).encode(), duration=2.0)
    assert transcript.format == "srt" and spans(transcript) == EXPECTED


def test_webvtt_phrase_cues_are_refused_with_what_to_send() -> None:
    vtt = "WEBVTT\n\n00:00.100 --> 00:00.900\n<v Ann>Hello world\n"
    with pytest.raises(InvalidTranscript, match="WebVTT subtitles time whole phrases.*Montreal Forced Aligner"):
        parse_transcript(vtt)


def test_binary_textgrid_says_to_save_as_text() -> None:
    with pytest.raises(InvalidTranscript, match="binary format; save it as text"):
        parse_transcript(b"ooBinaryFile\x08TextGrid" + bytes(20))


def test_textgrid_absurd_count_is_refused() -> None:
    grid = 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n2\n<exists>\n1e999\n'
    with pytest.raises(InvalidTranscript, match="count of tiers or intervals"):
        parse_transcript(grid)


@pytest.mark.parametrize("text", ['[{"word": "a", "start": 0, "end": 1' + "0" * 5000 + "}]", "[" * 100_000 + "]" * 100_000])
def test_json_too_long_a_number_or_too_deep_is_invalid_transcript(text: str) -> None:
    with pytest.raises(InvalidTranscript, match="thousands of digits or is nested too deeply"):
        parse_transcript(text)
