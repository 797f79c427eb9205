"""Transcript parsing: every supported format, its edge cases, and each rejection with its message."""

from __future__ import annotations

import json

import pytest

from app.errors import InvalidTranscript
from app.speech.transcripts import Transcript, Word, parse_transcript


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


# --- the service's JSON --------------------------------------------------------------------------------


def test_service_json_parses_numbers_and_numeric_strings() -> None:
    data = json.dumps([{"word": "hello", "start": 0.1, "end": "0.5"}, {"word": " world ", "start": "0.5", "end": 1}])
    transcript = parse_transcript(data.encode())
    assert transcript.format == "service-json"
    assert spans(transcript) == [("hello", 0.1, 0.5), ("world", 0.5, 1.0)]
    assert transcript.skipped == ()


def test_service_json_empty_list_is_a_valid_empty_transcript() -> None:
    assert parse_transcript(b"[]").words == ()
    assert parse_transcript(b"  \n").words == ()


def test_service_json_missing_key_names_item_and_key() -> None:
    with pytest.raises(InvalidTranscript, match=r'Item 1 .* no "end"'):
        parse_transcript(json.dumps([{"word": "a", "start": 0, "end": 1}, {"word": "b", "start": 1}]))


def test_service_json_bad_time_says_what_to_write() -> None:
    with pytest.raises(InvalidTranscript, match=r'"start" of item 0 is "soon"; give the time in seconds'):
        parse_transcript(json.dumps([{"word": "a", "start": "soon", "end": 1}]))
    with pytest.raises(InvalidTranscript, match="is True"):
        parse_transcript(json.dumps([{"word": "a", "start": True, "end": 1}]))


def test_service_json_empty_word_is_skipped_with_a_note() -> None:
    transcript = parse_transcript(json.dumps([{"word": " ", "start": 0, "end": 1}, {"word": "b", "start": 1, "end": 2}]))
    assert [w.word for w in transcript.words] == ["b"]
    assert "item 0 has an empty word" in transcript.skipped[0]


def test_parse_transcript_broken_json_reports_position() -> None:
    with pytest.raises(InvalidTranscript, match="does not parse: .* line 1 column"):
        parse_transcript(b'[{"word": "a", "start": 0,')


def test_parse_transcript_unknown_json_layout_lists_formats() -> None:
    with pytest.raises(InvalidTranscript, match="not in a known layout.*Gentle"):
        parse_transcript(b'{"hello": 1}')


# --- Google ASR / GENEA 2020 -----------------------------------------------------------------------------


def test_google_asr_genea2020_real_file_parses(genea_dir) -> None:
    transcript = parse_transcript((genea_dir / "transcript_genea2020_google_asr.json").read_bytes())
    assert transcript.format == "google-asr-json"
    assert len(transcript.words) == 77
    assert transcript.words[0] == Word("deep", 0.4, 0.8)
    assert transcript.words[1] == Word("learning", 0.8, 1.3)
    assert transcript.words[-1] == Word("understand.", 25.2, 26.0)  # "26s": a time without decimals
    assert all(a.end <= b.start + 1e-9 for a, b in zip(transcript.words, transcript.words[1:]))


def test_google_asr_camel_case_duration_objects_and_results_wrapper() -> None:
    document = {"results": [
        {"alternatives": [{"transcript": "hi there", "words": [
            {"endTime": {"nanos": 500000000}, "word": "hi"},  # protobuf JSON omits a zero startTime
            {"startTime": {"seconds": "0", "nanos": 500000000}, "endTime": {"seconds": "1", "nanos": 200000000}, "word": "there"},
        ]}, {"words": [{"startTime": "0s", "endTime": "9s", "word": "rival"}]}]},
        {"alternatives": [{"words": [{"startTime": "1.5s", "endTime": 2, "word": "again"}]}]},
    ]}
    transcript = parse_transcript(json.dumps(document))
    assert spans(transcript) == [("hi", 0.0, 0.5), ("there", 0.5, 1.2), ("again", 1.5, 2.0)]


def test_google_asr_single_result_object_and_response_wrapper() -> None:
    result = {"alternatives": [{"words": [{"start_time": "0.100s", "end_time": "0.300s", "word": "ok"}]}]}
    assert spans(parse_transcript(json.dumps(result))) == [("ok", 0.1, 0.3)]
    assert spans(parse_transcript(json.dumps({"response": {"results": [result]}}))) == [("ok", 0.1, 0.3)]


def test_google_asr_diarisation_uses_final_result_only() -> None:
    words = [{"startTime": "0s", "endTime": "0.5s", "word": "a"}, {"startTime": "0.5s", "endTime": "1s", "word": "b"}]
    document = {"results": [
        {"alternatives": [{"words": words}]},
        {"alternatives": [{"words": [dict(w, speakerTag=1) for w in words]}]},
    ]}
    transcript = parse_transcript(json.dumps(document))
    assert [w.word for w in transcript.words] == ["a", "b"]
    assert "diarisation" in transcript.skipped[0]


# --- GENEA 2022/23 TSV -----------------------------------------------------------------------------------


def test_tsv_header_crlf_blank_lines_and_bom() -> None:
    data = "\ufeffstart\tend\tword\r\n0.10\t0.45\tso\r\n\r\n0.45\t0.90\tyou know\r\n".encode("utf-8")
    transcript = parse_transcript(data)
    assert transcript.format == "genea-tsv"
    assert spans(transcript) == [("so", 0.1, 0.45), ("you know", 0.45, 0.9)]


def test_tsv_without_header_and_space_separated() -> None:
    assert spans(parse_transcript("0 0.5 hi\n0.5 1 there")) == [("hi", 0.0, 0.5), ("there", 0.5, 1.0)]


def test_tsv_bad_line_names_its_number() -> None:
    with pytest.raises(InvalidTranscript, match=r'Line 3 .*\("oops"\) does not start with two times'):
        parse_transcript("0\t0.5\thi\n0.5\t1\tthere\noops\n")


def test_tsv_plain_prose_is_not_a_transcript() -> None:
    with pytest.raises(InvalidTranscript, match=r'text without times \("hello this is just text"\).*align the text'):
        parse_transcript("hello this is just text")
    with pytest.raises(InvalidTranscript, match="not in a known format"):  # a time somewhere: not plain text
        parse_transcript("hello at 1.5 seconds")


def test_tsv_line_without_word_is_skipped_with_note() -> None:
    transcript = parse_transcript("0\t0.5\t\n0.5\t1\tthere\n")
    assert [w.word for w in transcript.words] == ["there"]
    assert transcript.skipped == ("line 1 has no word and was skipped",)


# --- Gentle, Whisper, TextGrid ---------------------------------------------------------------------------


def test_gentle_skips_unaligned_words_with_notes() -> None:
    document = {"transcript": "hello big world", "words": [
        {"alignedWord": "hello", "case": "success", "start": 0.2, "end": 0.6, "word": "hello"},
        {"case": "not-found-in-audio", "word": "big"},
        {"alignedWord": "world", "case": "success", "start": 0.9, "end": 1.3, "word": "world"},
    ]}
    transcript = parse_transcript(json.dumps(document))
    assert transcript.format == "gentle-json"
    assert spans(transcript) == [("hello", 0.2, 0.6), ("world", 0.9, 1.3)]
    assert transcript.skipped == ('"big" (word 1) was not aligned by Gentle (not-found-in-audio) and has no times; it was skipped',)


def test_whisper_segments_words_strip_spaces_and_skip_untimed() -> None:
    document = {"text": " Hello 42 there", "segments": [
        {"start": 0.0, "end": 2.0, "words": [{"word": " Hello", "start": 0.0, "end": 0.4, "probability": 0.9},
                                             {"word": " 42"}]},
        {"start": 2.0, "end": 3.0, "words": [{"word": " there", "start": 2.0, "end": 2.5}]},
    ]}
    transcript = parse_transcript(json.dumps(document))
    assert transcript.format == "whisper-json"
    assert spans(transcript) == [("Hello", 0.0, 0.4), ("there", 2.0, 2.5)]
    assert '"42"' in transcript.skipped[0]


def test_whisper_top_level_words_and_missing_word_timestamps() -> None:
    assert spans(parse_transcript(json.dumps({"words": [{"word": "hi", "start": 0, "end": 0.3}]}))) == [("hi", 0.0, 0.3)]
    with pytest.raises(InvalidTranscript, match="word_timestamps=True"):
        parse_transcript(json.dumps({"segments": [{"start": 0, "end": 1, "text": "hi"}]}))


LONG_TEXTGRID = '''File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0
xmax = 2.0
tiers? <exists>
size = 2
item []:
    item [1]:
        class = "IntervalTier"
        name = "words"
        xmin = 0
        xmax = 2.0
        intervals: size = 4
        intervals [1]:
            xmin = 0
            xmax = 0.5
            text = ""
        intervals [2]:
            xmin = 0.5
            xmax = 1.1
            text = "say ""hi"""
        intervals [3]:
            xmin = 1.1
            xmax = 1.5
            text = "café"
        intervals [4]:
            xmin = 1.5
            xmax = 2.0
            text = "sil"
    item [2]:
        class = "IntervalTier"
        name = "phones"
        xmin = 0
        xmax = 2.0
        intervals: size = 1
        intervals [1]:
            xmin = 0
            xmax = 2.0
            text = "AH"
'''


@pytest.mark.parametrize("encoding", ["utf-8", "utf-16", "utf-8-sig"])
def test_textgrid_long_format_word_tier_skips_silences(encoding: str) -> None:
    transcript = parse_transcript(LONG_TEXTGRID.encode(encoding))
    assert transcript.format == "textgrid"
    assert spans(transcript) == [('say "hi"', 0.5, 1.1), ("café", 1.1, 1.5)]
    assert transcript.skipped == ('tier "phones" was ignored; words were read from tier "words"',)


def test_textgrid_short_format() -> None:
    short = 'File type = "ooTextFile"\nObject class = "TextGrid"\n\n0\n1.5\n<exists>\n1\n"IntervalTier"\n"words"\n0\n1.5\n2\n0\n0.7\n"yes"\n0.7\n1.5\n""\n'
    assert spans(parse_transcript(short)) == [("yes", 0.0, 0.7)]


def test_textgrid_cut_short_is_rejected() -> None:
    with pytest.raises(InvalidTranscript, match="TextGrid is cut short"):
        parse_transcript(LONG_TEXTGRID[:400])


# --- encodings -------------------------------------------------------------------------------------------


def test_parse_transcript_falls_back_to_cp1252_with_note() -> None:
    transcript = parse_transcript("0\t0.5\tcafé\n".encode("cp1252"))
    assert transcript.words[0].word == "café"
    assert "not valid UTF-8" in transcript.skipped[0]


# --- validation ------------------------------------------------------------------------------------------


def service(*words: tuple[str, float, float]) -> str:
    return json.dumps([{"word": w, "start": s, "end": e} for w, s, e in words])


def test_validate_unsorted_without_overlap_is_sorted() -> None:
    transcript = parse_transcript(service(("b", 1.0, 1.5), ("a", 0.0, 0.5)))
    assert [w.word for w in transcript.words] == ["a", "b"]


def test_validate_overlap_beyond_tolerance_names_both_words() -> None:
    with pytest.raises(InvalidTranscript) as caught:
        parse_transcript(service(("a", 0.0, 0.6), ("b", 0.5, 1.0)))
    message = caught.value.detail
    assert 'the word "b" (item 1' in message and 'the word "a" (item 0' in message and "overlaps" in message and "0.100 s" in message
    assert caught.value.extra == {"index": 1}


def test_validate_tiny_overlap_is_tolerated() -> None:
    assert len(parse_transcript(service(("a", 0.0, 0.505), ("b", 0.5, 1.0))).words) == 2


def test_validate_negative_time_is_rejected() -> None:
    with pytest.raises(InvalidTranscript, match=r'the word "a" \(item 0, -0.100-0.500 s\) has a negative time'):
        parse_transcript(service(("a", -0.1, 0.5)))


def test_validate_reversed_times_are_rejected() -> None:
    with pytest.raises(InvalidTranscript, match=r'the word "b" .*1.000-0.800 s\) ends before it starts; swap'):
        parse_transcript(service(("a", 0.0, 0.5), ("b", 1.0, 0.8)))


def test_validate_not_finite_is_rejected() -> None:
    with pytest.raises(InvalidTranscript, match="is nan, which is not a time"):
        parse_transcript('[{"word": "hi", "start": 0, "end": NaN}]')  # json.loads takes NaN; times must not
    with pytest.raises(InvalidTranscript, match="does not start with two times"):
        parse_transcript("0.5\t1.0\thello\n0\tnan\thi")  # nor "inf", "nan", "1_0" or hex in a TSV


def test_validate_start_after_audio_is_rejected() -> None:
    with pytest.raises(InvalidTranscript, match=r'the word "b" .* starts at or after the end of the audio \(2.000 s\)'):
        parse_transcript(service(("a", 0.0, 0.5), ("b", 2.0, 2.2)), duration=2.0)


def test_validate_small_overrun_is_clamped_large_is_rejected() -> None:
    assert parse_transcript(service(("a", 1.5, 2.4)), duration=2.0).words == (Word("a", 1.5, 2.0),)
    with pytest.raises(InvalidTranscript, match=r"ends 0.700 s after the audio .* more than the 0.5 s"):
        parse_transcript(service(("a", 1.5, 2.7)), duration=2.0)


def test_validate_zero_length_word_is_kept() -> None:
    assert parse_transcript(service(("a", 0.5, 0.5))).words == (Word("a", 0.5, 0.5),)


def test_parse_transcript_mutated_documents_raise_only_invalid_transcript() -> None:
    """Seeded mutations of every JSON layout: a malformed transcript is a 422, never another exception."""
    import random

    layouts = [
        [{"word": "hi", "start": 0.1, "end": 0.4}],
        {"results": [{"alternatives": [{"words": [{"word": "hi", "startTime": "0.1s", "endTime": "0.4s"}]}]}]},
        {"words": [{"word": "hi", "case": "success", "start": 0.1, "end": 0.4}]},
        {"segments": [{"words": [{"word": "hi", "start": 0.1, "end": 0.4}]}], "word_segments": None},
        {"results": {"items": [{"type": "pronunciation", "start_time": "0.1", "end_time": "0.4",
                                "alternatives": [{"content": "hi"}]}]}},
        {"monologues": [{"elements": [{"type": "text", "value": "hi", "ts": 0.1, "end_ts": 0.4}]}]},
    ]
    junk: list[object] = [None, 5, "x", [], {}, {"a": 1}, [1, 2], -1.0, True, "0.4s"]
    rng = random.Random(7)

    def mutate(node: object) -> object:
        if isinstance(node, dict) and node and rng.random() < 0.7:
            key = rng.choice(list(node))
            return {**node, key: rng.choice(junk) if rng.random() < 0.5 else mutate(node[key])}
        if isinstance(node, list) and node and rng.random() < 0.7:
            return [mutate(node[0])] + node[1:]
        return rng.choice(junk)

    for _ in range(600):
        document = mutate(rng.choice(layouts))
        try:
            parse_transcript(json.dumps(document), duration=5.0)
        except InvalidTranscript:
            pass


def test_a_bug_in_a_reader_is_not_blamed_on_the_client(monkeypatch: pytest.MonkeyPatch) -> None:
    """Readers check layouts themselves; an exception they did not mean is ours (a 500 in tests), not a 422."""
    from app.speech import transcript_formats

    def buggy(items):  # type: ignore[no-untyped-def]
        return {}["missing"]

    monkeypatch.setattr(transcript_formats, "_read_service", buggy)
    with pytest.raises(KeyError):
        parse_transcript('[{"word": "a", "start": 0, "end": 1}]')


def test_a_word_longer_than_any_word_is_refused_before_it_reaches_the_tokenizer() -> None:
    """A 2-MB "word" would take the text encoder's tokenizer seconds and a gigabyte; no word is 100 characters."""
    parse_transcript(json.dumps([{"word": "Donaudampfschifffahrtsgesellschaftskapitän", "start": 0, "end": 1}]))
    with pytest.raises(InvalidTranscript, match=r'the word "<<<<<.*is 200000 characters long, more than any word \(100\)'):
        parse_transcript(json.dumps([{"word": "so", "start": 0, "end": 0.5},
                                     {"word": "<" * 200_000, "start": 0.5, "end": 1}]))


def test_recognisers_sentence_marks_and_noise_words_are_no_words() -> None:
    """Kaldi and Sphinx write <s>, </s>, !SIL, {NS}, ++NOISE++; Switchboard-style tags [laugh], [vocalized-noise]."""
    lines = ["0.0\t0.1\t<s>", "0.1\t0.4\thello", "0.4\t0.6\t!SIL", "0.6\t0.7\t{NS}", "0.7\t0.9\t[laugh]",
             "0.9\t1.2\tworld", "1.2\t1.3\t++NOISE++", "1.3\t1.4\t</s>"]
    assert [w.word for w in parse_transcript("\n".join(lines) + "\n").words] == ["hello", "world"]
