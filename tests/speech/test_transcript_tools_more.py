"""More transcripts as outside tools write them: Azure, faster-whisper, MFA JSON, Google v2 batch, CTM, Whisper's
TSV, Audacity's spectral lines, TextGrid tier names, and JSON that carries half of a UTF-16 pair."""

from __future__ import annotations

import json

import pytest

from app.errors import InvalidTranscript
from app.speech.transcripts import Transcript, parse_transcript
from tests.speech.conftest import textgrid_text

EXPECTED = [("Hello", 0.1, 0.45), ("world", 0.5, 0.9), ("again", 1.2, 1.6)]


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


def test_azure_batch_transcription_reads_the_best_words_in_ticks() -> None:
    def word(w: str, start: float, end: float) -> dict[str, object]:
        return {"word": w, "offset": f"PT{start}S", "duration": f"PT{end - start:.2f}S",
                "offsetInTicks": start * 1e7, "durationInTicks": round((end - start) * 1e7), "confidence": 0.9}

    phrase = {"recognitionStatus": "Success", "channel": 0, "offsetInTicks": 1e6, "durationInTicks": 1.5e7,
              "nBest": [{"confidence": 0.9, "lexical": "hello world again", "words": [word(*w) for w in EXPECTED]},
                        {"confidence": 0.1, "lexical": "yellow", "words": [word("yellow", 0.1, 0.9)]}]}
    doc = {"source": "https://x/a.wav", "durationInTicks": 2e7, "combinedRecognizedPhrases": [], "recognizedPhrases": [phrase]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "azure-speech-json" and spans(transcript) == EXPECTED


def test_ticks_and_milliseconds_become_the_seconds_they_are_without_float_noise() -> None:
    """1,000,000 ticks is 0.1 s, not 0.09999999999999999 (ticks times 1e-7): the times a client reads back."""
    ticks = {"recognizedPhrases": [{"channel": 0, "nBest": [{"words": [
        {"word": w, "offsetInTicks": a, "durationInTicks": b - a}
        for w, a, b in (("hello", 1_000_000, 4_000_000), ("world", 4_100_000, 7_300_000))]}]}]}
    words = parse_transcript(json.dumps(ticks), duration=2.0).words
    assert [(w.start, w.end) for w in words] == [(0.1, 0.4), (0.41, 0.73)]
    fast = {"combinedPhrases": [{"text": "hello world"}], "phrases": [{"channel": 0, "words": [
        {"text": "hello", "offsetMilliseconds": 100, "durationMilliseconds": 300},
        {"text": "world", "offsetMilliseconds": 410, "durationMilliseconds": 320}]}]}
    words = parse_transcript(json.dumps(fast), duration=2.0).words
    assert [(w.start, w.end) for w in words] == [(0.1, 0.4), (0.41, 0.73)]


def test_azure_sdk_results_read_nbest_words_and_say_when_times_are_missing() -> None:
    def result(words: list[tuple[str, float, float]]) -> dict[str, object]:
        return {"Id": "x", "RecognitionStatus": "Success", "Offset": 1e6, "Duration": 1e7, "DisplayText": "Hi.",
                "NBest": [{"Confidence": 0.9, "Lexical": " ".join(w for w, _, _ in words),
                           "Words": [{"Word": w, "Offset": round(a * 1e7), "Duration": round((b - a) * 1e7)}
                                     for w, a, b in words]}]}
    one = parse_transcript(json.dumps(result(EXPECTED)), duration=2.0)
    several = parse_transcript(json.dumps([result(EXPECTED[:2]), result(EXPECTED[2:])]), duration=2.0)
    assert spans(one) == spans(several) == EXPECTED
    bare = {"RecognitionStatus": "Success", "NBest": [{"Lexical": "hello world", "Confidence": 0.9}]}
    with pytest.raises(InvalidTranscript, match="no word times; ask for them"):
        parse_transcript(json.dumps(bare))


def test_faster_whisper_segments_and_whisperx_untimed_words() -> None:
    segments = [{"id": 1, "seek": 0, "start": 0.1, "end": 1.6, "text": " Hello world again", "tokens": [1],
                 "words": [{"start": a, "end": b, "word": f" {w}", "probability": 0.9} for w, a, b in EXPECTED]}]
    assert spans(parse_transcript(json.dumps(segments), duration=2.0)) == EXPECTED
    # WhisperX leaves numerals it cannot align with null or NaN times: skipped with a note, not a refusal.
    words = [{"word": w, "start": a, "end": b} for w, a, b in EXPECTED]
    words.insert(1, {"word": "1990", "start": None, "end": None, "score": float("nan")})
    words.insert(2, {"word": "2000", "start": float("nan"), "end": float("nan")})
    transcript = parse_transcript(json.dumps({"segments": [{"start": 0.1, "end": 1.6, "words": words}]}), duration=2.0)
    assert spans(transcript) == EXPECTED and len(transcript.skipped) == 2 and "1990" in transcript.skipped[0]


def test_mfa_json_and_google_v2_batch() -> None:
    mfa = {"start": 0, "end": 2.0, "tiers": {"phones": {"type": "interval", "entries": [[0.1, 0.2, "HH"]]},
                                              "words": {"type": "interval", "entries": [[a, b, w] for w, a, b in EXPECTED]
                                                        + [[1.6, 2.0, ""]]}}}
    transcript = parse_transcript(json.dumps(mfa), duration=2.0)
    assert transcript.format == "mfa-json" and spans(transcript) == EXPECTED and "phones" in transcript.skipped[0]
    words = [{"word": w, "startOffset": f"{a}s", "endOffset": f"{b}s"} for w, a, b in EXPECTED]
    batch = {"results": {"gs://bucket/a.wav": {"transcript": {"results": [{"alternatives": [{"words": words}]}]}}}}
    assert spans(parse_transcript(json.dumps(batch), duration=2.0)) == EXPECTED


@pytest.mark.parametrize("recording", ["cold_corpus", "1"])
def test_ctm_from_kaldi_and_nemo(recording: str) -> None:
    kaldi = "".join(f"{recording} 1 {a:.2f} {b - a:.2f} {w} 0.98\n" for w, a, b in EXPECTED)
    nemo = ";; a comment\n" + "".join(f"{recording} 1 {a:.2f} {b - a:.2f} {w} NA lex NA\n" for w, a, b in EXPECTED)
    for text in (kaldi, nemo):
        transcript = parse_transcript(text, duration=2.0)
        assert transcript.format == "ctm" and spans(transcript) == EXPECTED


def test_whisper_tsv_is_refused_with_how_to_get_word_times() -> None:
    with pytest.raises(InvalidTranscript, match="Whisper's TSV output.*--word_timestamps True"):
        parse_transcript("start\tend\ttext\n100\t1600\tHello world again\n")
    # The same header over word rows in seconds is a GENEA-style TSV, not Whisper's.
    assert spans(parse_transcript("start\tend\ttext\n" + "".join(f"{a}\t{b}\t{w}\n" for w, a, b in EXPECTED))) == EXPECTED


def test_tsv_variants_audacity_spectral_lines_and_a_confidence_column() -> None:
    audacity = "".join(f"{a:.6f}\t{b:.6f}\t{w}\n\\\t100.000000\t4000.000000\n" for w, a, b in EXPECTED)
    assert spans(parse_transcript(audacity, duration=2.0)) == EXPECTED
    spaced = parse_transcript("".join(f"{a} {b} {w} 0.98\n" for w, a, b in EXPECTED), duration=2.0)
    assert spans(spaced) == EXPECTED and "confidence" in spaced.skipped[0]
    with pytest.raises(InvalidTranscript, match="is 1e308, which is not a time"):
        parse_transcript("1e308\t2\thello\n")


def test_textgrid_word_tier_by_its_usual_names() -> None:
    phones = [(0.1, 0.2, "HH"), (0.2, 0.45, "AH0")]
    for name in ("ortho", "ORT-MAU", "transcription", "Word"):
        transcript = parse_transcript(textgrid_text(("phon", phones), (name, EXPECTED and [(a, b, w) for w, a, b in EXPECTED])), duration=2.0)
        assert spans(transcript) == EXPECTED, name
    only_phones = parse_transcript(textgrid_text(("phones", phones)), duration=2.0)
    assert [w.word for w in only_phones.words] == ["HH", "AH0"] and "read as words" in only_phones.skipped[-1]


def test_half_a_utf16_pair_in_json_becomes_the_replacement_character() -> None:
    """A tool that cut an emoji in two writes "\\ud83d": that is not text, so it is replaced where it enters."""
    transcript = parse_transcript('[{"word": "\\ud83d", "start": 0.1, "end": 0.4}, {"word": "ok\\udc00", "start": 0.5, "end": 0.9}]')
    assert [w.word for w in transcript.words] == ["\ufffd", "ok\ufffd"]
    with pytest.raises(InvalidTranscript, match='"start" of item 0 is "\ufffd"'):
        parse_transcript('[{"word": "ok", "start": "\\ud83d", "end": 2}]')
    whole = parse_transcript('[{"word": "\\ud83d\\ude00", "start": 0.1, "end": 0.4}]')  # a whole pair is kept
    assert whole.words[0].word == "\U0001f600"


def test_whisper_highlighted_words_and_youtube_karaoke_captions() -> None:
    line = "Hello world again"
    highlight = "WEBVTT\n\n" + "".join(
        f"00:00:0{a:.3f} --> 00:00:0{b:.3f}\n{line.replace(w, f'<u>{w}</u>')}\n\n" for w, a, b in EXPECTED)
    assert spans(parse_transcript(highlight, duration=2.0)) == EXPECTED
    karaoke = ("WEBVTT\nKind: captions\n\n00:00:00.100 --> 00:00:01.600 align:start position:0%\n"
               "Hello<00:00:00.500><c> world</c><00:00:01.200><c> again</c>\n\n"
               "00:00:01.600 --> 00:00:01.610 align:start position:0%\nHello world again\n\n")  # the rolling repeat
    transcript = parse_transcript(karaoke, duration=2.0)
    assert spans(transcript) == [("Hello", 0.1, 0.5), ("world", 0.5, 1.2), ("again", 1.2, 1.6)]
    assert "karaoke" in transcript.skipped[0]


@pytest.mark.parametrize("line", ["nan\tnan\tword", "inf\t1\tword", "1_0\t2\tword", "0x1\t2\tword"])
def test_tsv_times_that_float_would_take_are_refused_not_skipped_as_a_header(line: str) -> None:
    with pytest.raises(InvalidTranscript, match="Line 1 .* does not start with two times"):
        parse_transcript(line + "\n")


def test_words_tier_wins_over_an_orthographic_phrase_tier() -> None:
    phrase = [(0.1, 1.6, "Hello world again")]
    for other in ("transcription", "ortho"):
        transcript = parse_transcript(textgrid_text((other, phrase), ("words", [(a, b, w) for w, a, b in EXPECTED]),
                                                ("phones", [(0.1, 0.2, "HH")])), duration=2.0)
        assert spans(transcript) == EXPECTED, other


@pytest.mark.parametrize(("item", "said"), [({"uri": "gs://out/a.json"}, "written to gs://out/a.json"),
                                            ({"error": {"code": 3, "message": "bad audio"}}, "bad audio"),
                                            ({"transcript": "x"}, "holds no transcript")])
def test_google_v2_batch_without_a_transcript_says_why(item: dict, said: str) -> None:
    with pytest.raises(InvalidTranscript, match=said):
        parse_transcript(json.dumps({"results": {"gs://b/a.wav": item}}))
    with pytest.raises(InvalidTranscript, match="holds no transcript"):
        parse_transcript(json.dumps({"results": {"gs://b/a.wav": {"inlineResult": []}}}))


def test_azure_reads_the_channel_with_words() -> None:
    def phrase(channel: object, words: list[tuple[str, float, float]]) -> dict[str, object]:
        return {"channel": channel, "recognitionStatus": "Success" if words else "NoMatch",
                "nBest": [{"lexical": " ".join(w for w, _, _ in words),
                           "words": [{"word": w, "offsetInTicks": a * 1e7, "durationInTicks": (b - a) * 1e7}
                                     for w, a, b in words]}] if words else []}
    for silent, spoken in ((0, 1), ("0", [1])):  # an empty channel 0; channel values of odd types never a 500
        transcript = parse_transcript(json.dumps({"recognizedPhrases": [phrase(silent, []), phrase(spoken, EXPECTED)]}),
                                      duration=2.0)
        assert spans(transcript) == EXPECTED and "the one with the most words" in transcript.skipped[0]


def test_ctm_reads_the_first_channel_and_names_the_others() -> None:
    text = "".join(f"sw1 {ch} {a:.2f} {b - a:.2f} {w}\n" for ch, (w, a, b) in zip("ABA", EXPECTED))
    transcript = parse_transcript(text, duration=2.0)
    assert [w.word for w in transcript.words] == ["Hello", "again"] and "sw1 B (1 words) were not" in transcript.skipped[0]
    with pytest.raises(InvalidTranscript, match='start on line 2 of the CTM file is "1,5"'):
        parse_transcript("utt 1 0.5 0.3 hello\nutt 1 1,5 0.3 world\n")
    # Five tab-separated columns are a GENEA TSV with extra columns, not a CTM.
    assert parse_transcript("0.0\t0.5\thello\t4\tfive\n").format == "genea-tsv"


def test_real_youtube_and_whisper_highlight_layouts() -> None:
    youtube = ("WEBVTT\nKind: captions\nLanguage: en\n\n"
               "00:00:00.100 --> 00:00:01.000 align:start position:0%\n \nHello<00:00:00.500><c> world</c>\n\n"
               "00:00:01.000 --> 00:00:01.010 align:start position:0%\nHello world\n \n\n"
               "00:00:01.010 --> 00:00:01.600 align:start position:0%\nHello world\nagain<00:00:01.400><c> too</c>\n\n")
    transcript = parse_transcript(youtube, duration=2.0)
    assert [w.word for w in transcript.words] == ["Hello", "world", "again", "too"]
    assert spans(transcript)[1] == ("world", 0.5, 1.0) and "1 cues without word times" in transcript.skipped[1]
    gaps = ("WEBVTT\n\n00:00:00.100 --> 00:00:00.450\n<u>Hello</u> world again\n\n"
            "00:00:00.450 --> 00:00:00.500\nHello world again\n\n"  # Whisper's cue for the gap between two words
            "00:00:00.500 --> 00:00:00.900\nHello <u>world</u> again\n\n00:00:01.200 --> 00:00:01.600\nHello world <u>again</u>\n")
    assert spans(parse_transcript(gaps, duration=2.0)) == EXPECTED


def test_whisper_json_without_word_times_says_how_to_get_them() -> None:
    segments = [{"id": 0, "start": 0.1, "end": 1.6, "text": " Hello world again", "words": None}]
    with pytest.raises(InvalidTranscript, match="faster-whisper with word_timestamps=True"):
        parse_transcript(json.dumps(segments))
    with pytest.raises(InvalidTranscript, match="Whisper's TSV"):
        parse_transcript("start\tend\ttext\n0\t1200\tOkay.\n")  # a one-word first segment, still milliseconds


def test_an_underline_here_and_there_is_emphasis_and_unreadable_textgrid_times_are_noted() -> None:
    emphasis = ("WEBVTT\n\n00:00:00.100 --> 00:00:00.450\n<u>Hello</u>\n\n00:00:00.500 --> 00:00:00.900\nworld\n\n"
                "00:00:01.200 --> 00:00:01.600\nagain\n\n00:00:01.700 --> 00:00:01.900\n<u>Note</u> this phrase\n")
    with pytest.raises(InvalidTranscript, match="time whole phrases"):  # not read as the word "Note"
        parse_transcript(emphasis)
    assert spans(parse_transcript(emphasis.rsplit("\n\n", 1)[0] + "\n", duration=2.0)) == EXPECTED
    grid = textgrid_text(("words", [(a, b, w) for w, a, b in EXPECTED])).replace("xmin = 1.2\n", "xmin = 1e400\n")
    transcript = parse_transcript(grid, duration=2.0)
    assert [w.word for w in transcript.words] == ["Hello", "world"] and "too large to read" in transcript.skipped[-1]


def test_kaldi_outputs_that_are_not_word_ctms_say_what_to_run() -> None:
    """A CTM of word ids (before utils/int2sym.pl) and an alignment's integers are no transcript, said so."""
    with pytest.raises(InvalidTranscript, match=r"word ids, .*`utils/int2sym.pl -f 5 words.txt`"):
        parse_transcript("".join(f"utt1 1 {0.3 * i:.2f} 0.20 {word_id}\n" for i, word_id in enumerate((1, 45, 7, 7, 1203))))
    with pytest.raises(InvalidTranscript, match="has 9 fields; a CTM line has"):
        parse_transcript("utt1 1 1 1 2 2 2 3 3\n")
    counted = parse_transcript("utt1 1 0.10 0.30 I\nutt1 1 0.50 0.30 2024\n")  # a numeral among words is a word
    assert [w.word for w in counted.words] == ["I", "2024"]
    read_out = parse_transcript("utt1 1 0.10 0.30 3\nutt1 1 0.50 0.30 2\nutt1 1 0.90 0.30 1\n")  # a countdown
    assert [w.word for w in read_out.words] == ["3", "2", "1"]


@pytest.mark.parametrize("separator", [" ", "\t"])
def test_numbered_label_lines_are_refused_naming_the_number_column(separator: str) -> None:
    lines = "".join(separator.join([str(i + 1), str(a), str(b), w]) + "\n" for i, (w, a, b) in enumerate(EXPECTED))
    with pytest.raises(InvalidTranscript, match=r'Line 1 of the transcript \("1.0\.1.0\.45.Hello"\) numbers the word '
                                                "before its two times; remove that first column"):
        parse_transcript(lines, duration=2.0)
    assert spans(parse_transcript("".join(f"{a}\t{b}\t{w}\n" for w, a, b in EXPECTED), duration=2.0)) == EXPECTED


def test_a_line_of_tabs_and_a_word_is_no_header_to_skip() -> None:
    """A header names its columns; tabs before one word are a file of no known format, not an empty table."""
    with pytest.raises(InvalidTranscript, match="not in a known format"):
        parse_transcript("\t" * 10_000 + "x\n", duration=2.0)
    header_only = parse_transcript("start\tend\tword\n", duration=2.0)
    assert (header_only.format, header_only.words) == ("genea-tsv", ())
