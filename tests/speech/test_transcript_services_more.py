"""More hosted ASR and aligner layouts, and the text quirks of real files, each as its tool writes it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from app.errors import InvalidTranscript
from app.speech.transcripts import Transcript, parse_transcript

REPO = Path(__file__).resolve().parents[2]
EXPECTED = [("Hello", 0.1, 0.45), ("world", 0.5, 0.9), ("again", 1.2, 1.6)]


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


def test_google_result_without_word_times_says_how_to_ask_for_them() -> None:
    doc = {"results": [{"alternatives": [{"transcript": "hello world again", "confidence": 0.95}],
                        "resultEndTime": "2.600s", "languageCode": "en-us"}], "totalBilledTime": "3s"}
    with pytest.raises(InvalidTranscript, match="enableWordTimeOffsets"):
        parse_transcript(json.dumps(doc))


def test_elevenlabs_times_are_seconds_and_spacing_is_not_a_word() -> None:
    words = []
    for w, a, b in EXPECTED:
        words += [{"text": w, "start": a, "end": b, "type": "word", "speaker_id": "speaker_0", "logprob": -0.01},
                  {"text": " ", "start": b, "end": b + 0.05, "type": "spacing", "speaker_id": "speaker_0"}]
    words.append({"text": "(laughs)", "start": 1.7, "end": 1.9, "type": "audio_event"})
    doc = {"language_code": "eng", "language_probability": 0.99, "text": "Hello world again", "words": words}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "elevenlabs-json" and spans(transcript) == EXPECTED
    assert "1 audio events" in transcript.skipped[0]


def test_assemblyai_with_integer_milliseconds_is_still_assemblyai() -> None:
    doc = {"words": [{"text": w, "start": round(a * 1000), "end": round(b * 1000)} for w, a, b in EXPECTED]}
    assert parse_transcript(json.dumps(doc), duration=2.0).format == "assemblyai-json"


def test_speechmatics_json_v2_reads_word_items() -> None:
    results = [{"type": "word", "start_time": a, "end_time": b,
                "alternatives": [{"content": w, "confidence": 0.99, "language": "en", "speaker": "S1"}]}
               for w, a, b in EXPECTED]
    results.insert(2, {"type": "punctuation", "start_time": 0.9, "end_time": 0.9, "is_eos": True,
                       "alternatives": [{"content": ",", "confidence": 1.0}]})
    doc = {"format": "2.9", "job": {"id": "x", "duration": 2}, "metadata": {"type": "transcription"}, "results": results}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "speechmatics-json" and spans(transcript) == EXPECTED


def test_watson_reads_final_results_timestamps() -> None:
    stamps = [[w, a, b] for w, a, b in EXPECTED]
    doc = {"result_index": 0, "results": [
        {"final": False, "alternatives": [{"transcript": "hello", "timestamps": stamps[:1]}]},
        {"final": True, "alternatives": [{"transcript": "Hello world again ", "confidence": 0.94, "timestamps": stamps}]}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "watson-json" and spans(transcript) == EXPECTED
    assert transcript.skipped == ("1 interim results were skipped",)


def test_vosk_one_result_or_a_list_of_them() -> None:
    result = [{"conf": 1.0, "start": a, "end": b, "word": w} for w, a, b in EXPECTED]
    single = parse_transcript(json.dumps({"result": result, "text": "Hello world again"}), duration=2.0)
    assert single.format == "vosk-json" and spans(single) == EXPECTED
    several = [{"result": result[:2], "text": "Hello world"}, {"result": result[2:], "text": "again"}]
    assert spans(parse_transcript(json.dumps(several), duration=2.0)) == EXPECTED


def test_whisper_cpp_one_word_segments_and_phrases_refused() -> None:
    def segment(text: str, a: float, b: float) -> dict[str, object]:
        return {"timestamps": {"from": "00:00:00,000", "to": "00:00:00,000"},
                "offsets": {"from": round(a * 1000), "to": round(b * 1000)}, "text": " " + text}

    doc = {"systeminfo": "AVX = 1", "model": {"type": "base"}, "result": {"language": "en"},
           "transcription": [segment(w, a, b) for w, a, b in EXPECTED]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "whisper-cpp-json" and spans(transcript) == EXPECTED
    doc["transcription"] = [segment("Hello world again", 0.1, 1.6)]
    with pytest.raises(InvalidTranscript, match="--max-len 1"):
        parse_transcript(json.dumps(doc))


def test_whisper_cpp_full_json_builds_words_from_its_timed_tokens() -> None:
    """--output-json-full (-ojf): segments of phrases, each with tokens that carry times; sub-words are joined."""
    def token(text: str, a: float, b: float) -> dict[str, object]:
        return {"text": text, "timestamps": {"from": "", "to": ""}, "offsets": {"from": round(a * 1000),
                                                                                 "to": round(b * 1000)}, "id": 1, "p": 0.9}

    tokens = [token("[_BEG_]", 0, 0), token(" Hel", 0.1, 0.3), token("lo", 0.3, 0.45), token(" world", 0.5, 0.9),
              token(",", 0.9, 0.9), token(" again", 1.2, 1.6), token("[_TT_80]", 1.6, 1.6)]
    doc = {"systeminfo": "AVX = 1", "model": {"type": "base"}, "result": {"language": "en"},
           "transcription": [{"timestamps": {"from": "00:00:00,000", "to": "00:00:01,600"},
                              "offsets": {"from": 0, "to": 1600}, "text": " Hello world, again", "tokens": tokens}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "whisper-cpp-json"
    assert spans(transcript) == [("Hello", 0.1, 0.45), ("world,", 0.5, 0.9), ("again", 1.2, 1.6)]


@pytest.mark.parametrize("encoding", ["utf-32", "utf-32-be-with-mark", "utf-16"])
def test_a_transcript_with_a_utf_32_or_16_mark_is_read(encoding: str) -> None:
    text = json.dumps([{"word": "Grüße", "start": 0.1, "end": 0.4}], ensure_ascii=False)
    data = b"\x00\x00\xfe\xff" + text.encode("utf-32-be") if encoding == "utf-32-be-with-mark" else text.encode(encoding)
    assert spans(parse_transcript(data, duration=1.0)) == [("Grüße", 0.1, 0.4)]


def test_azure_fast_transcription_reads_words_in_milliseconds() -> None:
    words = [{"text": w, "offsetMilliseconds": round(a * 1000), "durationMilliseconds": round((b - a) * 1000)}
             for w, a, b in EXPECTED]
    doc = {"durationMilliseconds": 2000, "combinedPhrases": [{"text": "Hello world again."}],
           "phrases": [{"offsetMilliseconds": 100, "durationMilliseconds": 1500, "text": "Hello world again.",
                        "words": words, "locale": "en-US", "confidence": 0.9}]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert transcript.format == "azure-speech-json" and spans(transcript) == EXPECTED


def test_aws_channel_identification_reads_one_channel() -> None:
    def items(words: list[tuple[str, float, float]]) -> list[dict[str, object]]:
        return [{"type": "pronunciation", "start_time": str(a), "end_time": str(b),
                 "alternatives": [{"confidence": "0.99", "content": w}]} for w, a, b in words]

    other = [("yeah", 0.3, 0.6)]
    doc = {"results": {"transcripts": [{"transcript": "..."}], "items": items(sorted(EXPECTED + other, key=lambda w: w[1])),
                       "channel_labels": {"number_of_channels": 2, "channels": [
                           {"channel_label": "ch_0", "items": items(EXPECTED)},
                           {"channel_label": "ch_1", "items": items(other)}]}}}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert spans(transcript) == EXPECTED and "ch_0" in transcript.skipped[0]


TEXTGRID = '''File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0
xmax = 2
tiers? <exists>
size = {size}
item []:
{tiers}'''


def tier(name: str, intervals: list[tuple[float, float, str]]) -> str:
    body = "".join(f'        intervals [{i + 1}]:\n            xmin = {a}\n            xmax = {b}\n            text = "{t}"\n'
                   for i, (a, b, t) in enumerate(intervals))
    return (f'    item [1]:\n        class = "IntervalTier"\n        name = "{name}"\n        xmin = 0\n        xmax = 2\n'
            f"        intervals: size = {len(intervals)}\n{body}")


def test_textgrid_phrase_tier_is_refused_and_a_word_tier_beside_it_is_read() -> None:
    sentence = [(0.1, 1.6, "Hello world again")]
    with pytest.raises(InvalidTranscript, match="times whole phrases"):
        parse_transcript(TEXTGRID.format(size=1, tiers=tier("utterance", sentence)))
    words = [(a, b, w) for w, a, b in EXPECTED]
    both = TEXTGRID.format(size=2, tiers=tier("sentence", sentence) + tier("Mot", words))
    transcript = parse_transcript(both, duration=2.0)
    assert spans(transcript) == EXPECTED and 'tier "sentence" was ignored' in transcript.skipped[0]


def test_textgrid_with_the_old_short_header() -> None:
    text = 'File type = "ooTextFile short"\n"TextGrid"\n\n0\n2\n<exists>\n1\n"IntervalTier"\n"words"\n0\n2\n3\n' + "".join(
        f'{a}\n{b}\n"{w}"\n' for w, a, b in EXPECTED)
    assert spans(parse_transcript(text, duration=2.0)) == EXPECTED


def test_ctm_whose_first_word_is_a_numeral() -> None:
    text = "utt1 1 0.10 0.35 2024 1.00\nutt1 1 0.50 0.40 world 0.98\n"
    transcript = parse_transcript(text, duration=2.0)
    assert transcript.format == "ctm" and spans(transcript) == [("2024", 0.1, 0.45), ("world", 0.5, 0.9)]


def test_webvtt_character_references_are_decoded() -> None:
    text = "WEBVTT\n\n00:00:00.100 --> 00:00:00.450\nrock&amp;roll\n\n00:00:00.500 --> 00:00:00.900\n&lt;3\n"
    assert [w.word for w in parse_transcript(text).words] == ["rock&roll", "<3"]


def test_utf16_without_byte_order_mark_is_read_with_a_note() -> None:
    doc = json.dumps([{"word": w, "start": a, "end": b} for w, a, b in EXPECTED])
    transcript = parse_transcript(doc.encode("utf-16-le"), duration=2.0)
    assert spans(transcript) == EXPECTED and "UTF-16-LE" in transcript.skipped[0]


def test_a_time_with_an_underscore_is_refused_not_read_as_digits() -> None:
    with pytest.raises(InvalidTranscript, match="1_0"):
        parse_transcript(json.dumps([{"word": "a", "start": 0, "end": "1_0"}]))


@pytest.mark.parametrize("time", ["9" * 400 + ":00:00,000", "9" * 5000 + ":00:00,000", "0" * 5000 + "1000:00:00,000"])
def test_subtitle_cue_hours_far_past_any_recording_are_refused(time: str) -> None:
    for text in (f"1\n{time} --> 00:00:02,000\nhello\n", f"WEBVTT\n\n00:00:01.000 --> 00:00:02.000\nhi<{time.replace(',', '.')}><c> x</c>\n"):
        with pytest.raises(InvalidTranscript, match="far past any recording"):
            parse_transcript(text)
    leading_zeros = "0" * 5000 + "0:00:00,300"  # 4300 digits and more are too many for int(), not for the hour 0
    assert parse_transcript(f"1\n{leading_zeros} --> 00:00:00,800\nhello\n").words[0].start == 0.3


def test_a_tier_name_of_a_megabyte_costs_no_more_than_a_short_one() -> None:
    """The name was repeated into every word's place and every note: a 1-MB name on 2000 intervals took 2 GB."""
    n = 2000
    intervals = "".join(f'{i} {i + 1} "a"\n' for i in range(n))
    names = ["x" * 1_000_000 + "words"] + [f"other{k}" + "y" * 100_000 for k in range(8)]
    tiers = "".join(f'"IntervalTier"\n"{name}"\n0\n{n}\n{n if k == 0 else 0}\n{intervals if k == 0 else ""}'
                    for k, name in enumerate(names))
    grid = f'File type = "ooTextFile"\nObject class = "TextGrid"\n\n0\n{n}\n<exists>\n{len(names)}\n{tiers}'
    transcript = parse_transcript(grid)
    assert len(transcript.words) == n
    [note] = transcript.skipped  # one note for the eight tiers not read, each name shortened
    assert note.startswith('tiers "other0yyy') and "and 5 more were ignored" in note and len(note) < 300
    broken = grid.replace(f'{n - 1} {n} "a"', f'{n} {n - 1} "a"')  # the last interval ends before it starts
    with pytest.raises(InvalidTranscript) as refused:
        parse_transcript(broken)
    assert len(refused.value.detail) < 600


HOSTILE = {  # each once made a regular expression scan quadratic: a 2 MiB upload held the GIL for hours
    "tsv digits then a letter": "1" * 2_000_000 + "x\t1\tword\n",
    "subtitle line of '<'": "1\n00:00:01,000 --> 00:00:02,000\n" + "<" * 2_000_000 + "\n",
    "subtitle line of '<u>'": "1\n00:00:01,000 --> 00:00:02,000\n<u>a</u>\n\n2\n00:00:02,000 --> 00:00:03,000\n" + "<u>" * 600_000 + "\n",
    "TextGrid '[' and spaces": 'File type = "ooTextFile"\nObject class = "TextGrid"\n[' + " " * 2_000_000,
}


@pytest.mark.parametrize("name", HOSTILE)
def test_hostile_transcripts_are_answered_promptly(name: str, tmp_path: Path) -> None:
    """Not a speed test: a linear scan takes well under a second, the old quadratic one hours. It runs in a
    child process so that a regression fails at the timeout instead of holding the suite."""
    (tmp_path / "hostile").write_text(HOSTILE[name])
    code = ("import sys; from app.errors import InvalidTranscript; from app.speech.transcripts import parse_transcript\n"
            "try: parse_transcript(open(sys.argv[1], 'rb').read())\nexcept InvalidTranscript: pass")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "hostile")], cwd=REPO, check=True, timeout=30)


def test_elevenlabs_and_assemblyai_are_told_apart_by_the_word_type_not_the_number_type() -> None:
    eleven = {"words": [{"text": "hi", "start": 1, "end": 2, "type": "word"}]}  # whole seconds, as JSON.stringify(1.0)
    assert spans(parse_transcript(json.dumps(eleven))) == [("hi", 1.0, 2.0)]
    assembly = {"words": [{"text": "hi", "start": 100.0, "end": 500.0, "confidence": 0.9}]}  # float milliseconds
    transcript = parse_transcript(json.dumps(assembly))
    assert transcript.format == "assemblyai-json" and spans(transcript) == [("hi", 0.1, 0.5)]


def test_vosk_list_with_a_silent_utterance() -> None:
    doc = [{"result": [{"conf": 1.0, "start": a, "end": b, "word": w} for w, a, b in EXPECTED]}, {"text": ""}]
    assert spans(parse_transcript(json.dumps(doc), duration=2.0)) == EXPECTED


def test_an_ampersand_in_subtitles_stays_text() -> None:
    srt = "1\n00:00:00,100 --> 00:00:00,450\nR&B\n\n2\n00:00:00,500 --> 00:00:00,900\nthis&nothing\n"
    assert [w.word for w in parse_transcript(srt).words] == ["R&B", "this&nothing"]


def test_srt_without_blank_lines_and_with_dialogue_dashes() -> None:
    srt = ("1\n00:00:00,100 --> 00:00:00,450\n- Hello\n2\n00:00:00,500 --> 00:00:00,900\n- world\n"
           "3\n00:00:01,200 --> 00:00:01,600\nagain\n")
    assert spans(parse_transcript(srt, duration=2.0)) == EXPECTED


def test_unknown_speech_and_noise_tokens_of_aligners_are_not_words() -> None:
    ctm = "".join(f"utt 1 {a:.2f} {b - a:.2f} {w}\n" for w, a, b in EXPECTED)
    ctm += "utt 1 1.70 0.05 <unk>\nutt 1 1.80 0.05 [noise]\n"
    assert spans(parse_transcript(ctm, duration=2.0)) == EXPECTED
    tier_words = [(a, b, w) for w, a, b in EXPECTED] + [(1.7, 1.75, "spn"), (1.8, 1.85, "<unk>")]
    assert spans(parse_transcript(TEXTGRID.format(size=1, tiers=tier("words", tier_words)), duration=2.0)) == EXPECTED


def test_vosk_unknown_word_token_is_skipped_with_a_note() -> None:
    result = [{"conf": 1.0, "start": a, "end": b, "word": w} for w, a, b in EXPECTED]
    result.append({"conf": 0.4, "start": 1.7, "end": 1.8, "word": "[unk]"})
    transcript = parse_transcript(json.dumps({"result": result, "text": "hello world again"}), duration=2.0)
    assert spans(transcript) == EXPECTED and "[unk]" in transcript.skipped[-1]


def test_text_words_with_fractional_times_are_seconds_not_assemblyai_milliseconds() -> None:
    doc = {"words": [{"text": w, "start": a, "end": b} for w, a, b in EXPECTED]}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert spans(transcript) == EXPECTED and transcript.format == "words-json"
    assert "read as seconds" in transcript.skipped[0]
    as_strings = {"words": [{"text": w, "start": str(a), "end": str(b)} for w, a, b in EXPECTED]}
    assert spans(parse_transcript(json.dumps(as_strings), duration=2.0)) == EXPECTED


@pytest.mark.parametrize("doc", [
    {"results": {"items": [], "transcripts": [{"transcript": "hello world"}]}},  # AWS
    {"results": {"channels": [{"alternatives": [{"transcript": "hello world", "words": []}]}]}},  # Deepgram
    {"id": "x", "status": "completed", "text": "hello world", "words": []},  # AssemblyAI
    {"text": " hello world", "segments": [{"start": 0, "end": 1, "text": " hello world", "words": []}]},  # Whisper
])
def test_a_result_with_text_but_no_timed_word_is_refused_with_how_to_get_them(doc: dict) -> None:
    """Read as no words, the reply would name the transcript as used while the motion followed the audio alone."""
    with pytest.raises(InvalidTranscript) as refused:
        parse_transcript(json.dumps(doc), duration=2.0)
    assert refused.value.detail.startswith('The transcript holds text ("hello world") but no word with its own times; '
                                           "ask the recogniser for word timestamps")
    assert "leave the transcript out" in refused.value.detail
    assert ("word_timestamps=True" in refused.value.detail) == ("segments" in doc)


def test_gentle_with_no_word_aligned_is_refused() -> None:
    doc = {"transcript": "hello world", "words": [
        {"case": "not-found-in-audio", "word": w, "startOffset": 0, "endOffset": 5} for w in ("hello", "world")]}
    with pytest.raises(InvalidTranscript, match=r"Gentle aligned none of the transcript's 2 words .*belongs to this audio"):
        parse_transcript(json.dumps(doc), duration=2.0)
    doc["words"][1] |= {"case": "success", "start": 0.5, "end": 0.9}  # one aligned word is a transcript
    assert [w.word for w in parse_transcript(json.dumps(doc), duration=2.0).words] == ["world"]


def test_empty_results_are_named_by_their_envelope() -> None:
    assembly = {"id": "x", "status": "completed", "audio_url": "https://x/a.wav", "text": "", "words": []}
    speechmatics = {"format": "2.9", "job": {"id": "x"}, "metadata": {}, "results": []}
    assert parse_transcript(json.dumps(assembly), duration=2.0).format == "assemblyai-json"
    assert parse_transcript(json.dumps(speechmatics), duration=2.0).format == "speechmatics-json"


def test_silence_transcribed_as_silence_is_no_words_and_no_note() -> None:
    for doc in ({"text": "", "segments": []}, [{"text": "", "result": []}] * 2, [],
                {"text": " ...", "segments": [{"start": 0, "end": 1, "text": " ...", "words": []}]},
                {"results": {"channels": []}}):
        transcript = parse_transcript(json.dumps(doc), duration=2.0)
        assert (transcript.words, transcript.skipped) == ((), ()), doc


def test_deepgram_multichannel_reads_the_channel_with_words() -> None:
    words = [{"word": w.lower(), "punctuated_word": w, "start": a, "end": b} for w, a, b in EXPECTED]
    doc = {"results": {"channels": [{"alternatives": [{"transcript": "", "words": []}]},
                                    {"alternatives": [{"transcript": "Hello world again", "words": words}]}]}}
    transcript = parse_transcript(json.dumps(doc), duration=2.0)
    assert spans(transcript) == EXPECTED and "channel 1, the one with the most words" in transcript.skipped[0]


def test_subtitle_cues_of_music_sounds_speakers_and_nothing_are_not_words() -> None:
    cues = [("♪ ♪", 0.0, 0.08), ("Hello", 0.1, 0.45), ("[Music]", 0.46, 0.48), ("[SPEAKER_00]: world", 0.5, 0.9),
            ("(applause)", 0.95, 1.1), ("again", 1.2, 1.6), (" ", 1.7, 1.8)]
    srt = "".join(f"{n}\n00:00:0{a:.3f} --> 00:00:0{b:.3f}\n{text}\n\n".replace(".", ",")
                  for n, (text, a, b) in enumerate(cues, start=1))
    transcript = parse_transcript(srt, duration=2.0)
    assert spans(transcript) == EXPECTED
    assert "3 cues describing sound" in transcript.skipped[0] and "1 cues without text" in transcript.skipped[1]


def test_word_times_in_milliseconds_are_named_as_such() -> None:
    doc = [{"word": w, "start": a * 1000, "end": b * 1000} for w, a, b in EXPECTED]
    with pytest.raises(InvalidTranscript, match=r"look like milliseconds: give them in seconds \(divide by 1000\)"):
        parse_transcript(json.dumps(doc), duration=2.0)
    short_audio = [{"word": w, "start": a + 5, "end": b + 5} for w, a, b in EXPECTED]  # seconds of longer audio
    with pytest.raises(InvalidTranscript, match="remove it or send the audio it belongs to"):
        parse_transcript(json.dumps(short_audio), duration=0.05)  # /1000 they would fit, as words of 0.3 ms
    late = [{"word": "hi", "start": 5.0, "end": 5.5}]  # past the audio, but not milliseconds
    with pytest.raises(InvalidTranscript, match="remove it or send the audio it belongs to"):
        parse_transcript(json.dumps(late), duration=2.0)


def test_praat_chronological_textgrid_reads_the_word_tier() -> None:
    chronological = (
        '"Praat chronological TextGrid text file"\n0 1.8   ! Time domain.\n2   ! Number of tiers.\n'
        '"IntervalTier" "words" 0 1.8\n"TextTier" "events" 0 1.8\n\n'
        '1 0 0.1\n""\n\n1 0.1 0.45\n"Hello"\n\n2 0.3\n"a click!"\n\n1 0.45 0.5\n""\n\n'
        '1 0.5 0.9\n"world"\n\n1 1.2 1.6\n"again"\n')
    transcript = parse_transcript(chronological, duration=2.0)
    assert transcript.format == "textgrid" and spans(transcript) == EXPECTED
    with pytest.raises(InvalidTranscript, match="names tier 3, which it does not declare"):
        parse_transcript(chronological + '\n3 1.7 1.8\n"x"\n')


def test_ctm_with_tabs_is_ctm_and_a_tsv_with_numeric_columns_stays_tsv() -> None:
    ctm = "".join(f"utt1\t1\t{a:.2f}\t{b - a:.2f}\t{w}\t0.98\n" for w, a, b in EXPECTED)
    transcript = parse_transcript(ctm, duration=2.0)
    assert transcript.format == "ctm" and spans(transcript) == EXPECTED
    tsv = "".join(f"{a}\t{b}\t{w}\t0.5\t1\n" for w, a, b in EXPECTED)
    assert parse_transcript(tsv, duration=2.0).format == "genea-tsv"


def test_subtitle_times_with_seconds_past_59_are_refused() -> None:
    with pytest.raises(InvalidTranscript, match="minutes and seconds run to 59"):
        parse_transcript("1\n00:00:99,999 --> 00:01:40,500\nhi\n")
    assert spans(parse_transcript("1\n01:00:59,000 --> 01:00:59,500\nhi\n")) == [("hi", 3659.0, 3659.5)]


def test_deepgram_utterances_alone_give_the_words_of_the_busiest_channel() -> None:
    """utterances=true with the channels left out of what was saved: each utterance holds its words."""
    def utterance(channel: int, words: list[tuple[str, float, float]]) -> dict:
        return {"start": words[0][1], "end": words[-1][2], "channel": channel, "transcript": " ".join(w for w, *_ in words),
                "words": [{"word": w.lower(), "punctuated_word": w, "start": s, "end": e} for w, s, e in words]}
    doc = {"metadata": {}, "results": {"utterances": [utterance(0, EXPECTED[:2]), utterance(1, [("Hi", 0.2, 0.4)]),
                                                      utterance(0, EXPECTED[2:])]}}
    transcript = parse_transcript(json.dumps(doc))
    assert transcript.format == "deepgram-json" and spans(transcript) == EXPECTED
    assert "2 channels found" in transcript.skipped[0]
    doc["results"]["utterances"][1]["channel"] = "²"  # a channel that is no number is still a channel
    assert spans(parse_transcript(json.dumps(doc))) == EXPECTED


@pytest.mark.parametrize("key", ["sentences", "paragraphs"])
def test_assemblyai_sentences_and_paragraphs_hold_the_words(key: str) -> None:
    """GET /v2/transcript/{id}/sentences (or /paragraphs): each part with its words, times in milliseconds."""
    parts = [{"text": "Hello world.", "start": 100, "end": 900,
              "words": [{"text": w, "start": int(s * 1000), "end": int(e * 1000), "confidence": 0.9} for w, s, e in EXPECTED[:2]]},
             {"text": "Again.", "start": 1200, "end": 1600, "words": [{"text": "again", "start": 1200, "end": 1600}]}]
    transcript = parse_transcript(json.dumps({key: parts, "id": "abc", "confidence": 0.9}))
    assert transcript.format == "assemblyai-json" and spans(transcript) == EXPECTED


def test_json_lines_of_vosk_results_are_read_as_one_transcript() -> None:
    """Vosk's examples print rec.Result() for every chunk: one JSON object a line, silence as {"text": ""}."""
    lines = [{"result": [{"conf": 1.0, "word": w.lower(), "start": s, "end": e}], "text": w.lower()} for w, s, e in EXPECTED]
    text = "\n".join(json.dumps(line) for line in [lines[0], {"text": ""}, *lines[1:]]) + "\n"
    transcript = parse_transcript(text)
    assert transcript.format == "vosk-json" and spans(transcript) == [(w.lower(), s, e) for w, s, e in EXPECTED]
    service = "\n".join(json.dumps({"word": w, "start": s, "end": e}) for w, s, e in EXPECTED)  # JSON Lines of words
    assert spans(parse_transcript(service)) == EXPECTED
    with pytest.raises(InvalidTranscript, match="does not parse: Expecting ':' delimiter at line 2"):
        parse_transcript('{"text": "a"}\n{"text"')  # the second object is cut short
    with pytest.raises(InvalidTranscript, match="does not parse: Extra data at line 1 column 15"):
        parse_transcript('{"text": "a"} [1]')


def test_vosk_results_as_its_example_script_prints_them_are_one_transcript() -> None:
    """rec.Result() is pretty-printed, and a script printing each one writes them one after another, with
    PartialResult() guesses between them; the guesses' words come again, timed, in the results."""
    def pretty(words: list[tuple[str, float, float]]) -> str:
        items = ",".join('{\n      "conf" : 1.000000,\n      "end" : %f,\n      "start" : %f,\n      "word" : "%s"\n    }'
                         % (e, s, w.lower()) for w, s, e in words)
        return '{\n  "result" : [%s],\n  "text" : "%s"\n}' % (items, " ".join(w.lower() for w, _, _ in words))
    printed = ('{\n  "partial" : "hello"\n}\n' + pretty(EXPECTED[:2]) + "\n"
               + '{\n  "partial" : ""\n}\n' + pretty(EXPECTED[2:]) + "\n")
    transcript = parse_transcript(printed)
    assert transcript.format == "vosk-json" and spans(transcript) == [(w.lower(), s, e) for w, s, e in EXPECTED]


def test_segments_dumped_as_tuples_say_how_to_keep_their_field_names() -> None:
    segments = [[0, 0, 0.1, 0.9, " Hello world", [50364], -0.2, 1.1, 0.01, [[0.1, 0.45, " Hello", 0.9]], 0.0]]
    with pytest.raises(InvalidTranscript, match=r"list of lists: field names are gone .*asdict"):
        parse_transcript(json.dumps(segments))


@pytest.mark.parametrize(("doc", "said"), [
    ({"id": "x", "status": "queued", "text": None, "words": None}, "still queued; poll it"),
    ({"id": "x", "status": "error", "error": "Download error", "words": None}, "failed (Download error)"),
    ({"TranscriptionJob": {"TranscriptionJobName": "j", "TranscriptionJobStatus": "IN_PROGRESS"}},
     "job description (TranscriptionJobStatus IN_PROGRESS)"),
    ({"TranscriptionJob": {"TranscriptionJobStatus": "FAILED", "FailureReason": "Unsupported audio"}},
     "FAILED: Unsupported audio"),
    ({"name": "operations/123", "metadata": {}, "done": False}, '"done": false'),
    ({"error": {"message": "Invalid file format.", "type": "invalid_request_error"}}, "error reply (Invalid file format.)"),
    ({"err_code": "Bad Request", "err_msg": "Bad Request: failed to process audio"}, "Deepgram's error reply"),
])
def test_a_recognisers_unfinished_job_or_error_reply_says_so(doc: dict, said: str) -> None:
    """What a script saves when it writes whatever the API answered: named for what it is, not "unknown layout"."""
    with pytest.raises(InvalidTranscript) as refused:
        parse_transcript(json.dumps(doc))
    assert said in refused.value.detail and "known layout" not in refused.value.detail


def test_a_wav_sent_as_the_transcript_is_named() -> None:
    with pytest.raises(InvalidTranscript, match="This is a WAV file, not a transcript"):
        parse_transcript(b"RIFF\x24\x00\x00\x00WAVEfmt " + bytes(40))
