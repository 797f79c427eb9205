"""JSON transcripts: the service's own layout, Google, Gentle, Whisper, Vosk, transformers' pipeline, aeneas and
Montreal Forced Aligner, told apart by their keys (the hosted recognisers' own layouts are in
:mod:`~app.speech.transcript_services`).

Each reader returns ``(format_name, words, notes)``; ``notes`` say what was skipped and why, so a user can see
that a Gentle word was not aligned or that Whisper left a numeral without times.
"""

from __future__ import annotations

import math
from typing import Any

from app.errors import InvalidTranscript, shortened
from app.speech import transcript_services as services
from app.speech.transcript_tiers import read_mfa_json
from app.speech.timed_words import SUPPORTED, RawWord, Read, holds_phrases, most_words, seconds, word_text

# Google writes durations as "1.500s"; protobuf JSON may also give {"seconds": "1", "nanos": 500000000}.
_GOOGLE_START = ("start_time", "startTime", "startOffset", "start_offset")
_GOOGLE_END = ("end_time", "endTime", "endOffset", "end_offset")
_DIARISATION_KEYS = ("speakerTag", "speaker_tag", "speakerLabel", "speaker_label")


def _dicts(items: object, what: str) -> list[dict[str, Any]]:
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise InvalidTranscript(f"{what} must be a list of objects; the transcript should be one of {SUPPORTED}.")
    return items


def read_json(document: object) -> Read:
    """Dispatch a parsed JSON document to its format by the keys it has.

    A recogniser's result that holds text but not one timed word is refused with how to ask for word times:
    run on it, the motion would follow the audio alone while the reply named a transcript as used. A result
    of silence (no text, or only punctuation) holds no words and is read as such.
    """
    fmt, words, notes = _read_json_layout(document)
    text = _spoken_text(document) if not words and not notes else None
    if text:
        raise InvalidTranscript(
            f'The transcript holds text ("{text[:40]}") but no word with its own times; ask the recogniser for word '
            f"timestamps{_WORD_TIMES_HINT.get(fmt, '')}, or leave the transcript out to run on the audio alone.")
    return fmt, words, notes


# How each recogniser is asked for word times, where a result with text and an empty word list could be that.
# A result with no word list at all (Google, Azure, Whisper without "words") is refused by its reader instead.
_WORD_TIMES_HINT = {"whisper-json": " (Whisper: word_timestamps=True)",
                    "azure-speech-json": ' ("wordLevelTimestampsEnabled")'}


def _spoken_text(document: object, depth: int = 0) -> str | None:
    """The first non-empty "text" or "transcript" string in the document (bounded depth), else None."""
    if depth > 8:
        return None
    if isinstance(document, dict):
        for key in ("text", "transcript"):
            value = document.get(key)
            if isinstance(value, str) and any(c.isalnum() for c in value):
                return " ".join(value.split())
        children: Any = document.values()
    elif isinstance(document, list):
        children = document
    else:
        return None
    for child in children:
        if isinstance(child, dict | list) and (found := _spoken_text(child, depth + 1)):
            return found
    return None


def _read_json_layout(document: object) -> Read:
    if isinstance(document, list):
        if not document:
            return "service-json", [], []
        if all(isinstance(item, list) for item in document):
            raise InvalidTranscript(
                "The JSON is a list of lists: field names are gone (faster-whisper's segments dumped as tuples, "
                "json.dumps(list(segments)), are such a list). Write objects: [asdict(s) for s in segments] (from "
                "dataclasses; segment._asdict() before faster-whisper 1.0) with word_timestamps=True.")
        items = _dicts(document, "The top-level list")
        if all(_vosk_words(item) is not None for item in items):  # Vosk: a result per utterance
            return _read_vosk([word for item in items for word in _vosk_words(item) or []])
        if all("alternatives" in item for item in items):
            return _read_google(items)
        if all("word" in item for item in items):
            return _read_service(items)
        if all("words" in item for item in items):  # faster-whisper: [asdict(segment) for segment in segments]
            return _read_whisper({"segments": items})
        if all("NBest" in item for item in items):  # Azure Speech SDK: one detailed result per utterance
            return services.read_azure({"recognizedPhrases": items})
    elif isinstance(document, dict):
        if (why := services.unfinished(document)) is not None:
            raise InvalidTranscript(why)
        if isinstance(document.get("response"), dict):  # a long-running recognize operation
            document = document["response"]
        for test, read in ((services.is_aws, services.read_aws), (services.is_deepgram, services.read_deepgram),
                           (services.is_revai, services.read_revai), (services.is_elevenlabs, services.read_elevenlabs),
                           (services.is_assemblyai, services.read_assemblyai), (services.is_azure, services.read_azure),
                           (services.is_speechmatics, services.read_speechmatics),
                           (services.is_watson, services.read_watson), (services.is_azure_fast, services.read_azure_fast),
                           (services.is_whisper_cpp, services.read_whisper_cpp)):
            if test(document):
                return read(document)
        if (vosk := _vosk_words(document)) is not None:  # Vosk / Kaldi recognizer, SetWords(True)
            return _read_vosk(vosk)
        if document and set(document) <= {"text", "partial"}:  # text with no times at all
            raise InvalidTranscript(
                "The JSON holds only text, no word times. Ask the recogniser for word times (Vosk: SetWords(True); "
                "Whisper: word_timestamps=True) or align the text to the audio (Montreal Forced Aligner, Gentle, "
                "WhisperX).")
        if isinstance(document.get("chunks"), list):  # Hugging Face transformers' speech-recognition pipeline
            return _read_pipeline_chunks(_dicts(document["chunks"], '"chunks"'))
        if isinstance(document.get("fragments"), list):  # aeneas sync map
            return _read_aeneas(_dicts(document["fragments"], '"fragments"'))
        if "DisplayText" in document and "RecognitionStatus" in document:  # Azure SDK, simple output format
            raise InvalidTranscript("The Azure Speech result has the text but no word times; ask for the detailed "
                                    "format with word times (SDK: speech_config.request_word_level_timestamps(); "
                                    "REST: format=detailed&wordLevelTimestamps=true).")
        if isinstance(document.get("tiers"), dict):
            return read_mfa_json(document["tiers"])
        tiers = document.get("tiers")
        if isinstance(tiers, list) and tiers and all(isinstance(t, dict) and "name" in t and "entries" in t for t in tiers):
            # praatio's textgrid_json: the same tiers as a list, each naming itself
            _, words, notes = read_mfa_json({str(t["name"]): t for t in tiers})
            return "textgrid-json", words, notes
        if isinstance(document.get("results"), dict):  # Google v2 batchRecognize: results by audio URI
            return _read_google(_google_v2_results(document["results"]))
        if "results" in document:
            return _read_google(_dicts(document["results"], '"results"'))
        if "alternatives" in document:
            return _read_google([document])
        words = document.get("words")
        if isinstance(words, list) and any(isinstance(w, dict) and "case" in w for w in words):
            return _read_gentle(_dicts(words, '"words"'))
        if "segments" in document or "word_segments" in document or isinstance(words, list):
            return _read_whisper(document)
    raise InvalidTranscript(f"The JSON transcript is not in a known layout; send {SUPPORTED}.")


def _read_service(items: list[dict[str, Any]]) -> Read:
    words: list[RawWord] = []
    notes: list[str] = []
    for i, item in enumerate(items):
        for key in ("word", "start", "end"):
            if key not in item:
                raise InvalidTranscript(f'Item {i} of the transcript has no "{key}"; each item needs "word", "start" and "end" (seconds).')
        word = word_text(item["word"], f'"word" of item {i}')
        start = seconds(item["start"], f'"start" of item {i}')
        end = seconds(item["end"], f'"end" of item {i}')
        if not word:
            notes.append(f"item {i} has an empty word and was skipped")
            continue
        words.append(RawWord(word, start, end, f"item {i}"))
    return "service-json", words, notes


def _read_vosk(items: object) -> Read:
    """Vosk: result[] of {"word", "start", "end", "conf"}, the service's own word layout (its "[unk]" is skipped
    with the other noise labels, by parse_transcript)."""
    _, words, notes = _read_service(_dicts(items, '"result"'))
    return "vosk-json", words, notes


def _vosk_words(item: dict[str, Any]) -> list[Any] | None:
    """The words of one Vosk result: "result" (SetWords), that of the best alternative (SetMaxAlternatives), none
    for silence ({"text": ""}); None if the item is not Vosk's."""
    if isinstance(item.get("result"), list):
        return item["result"]
    alternatives = item.get("alternatives")
    if isinstance(alternatives, list) and alternatives and isinstance(alternatives[0], dict):
        result = alternatives[0].get("result")
        return result if isinstance(result, list) else None
    if item and set(item) <= {"partial", "partial_result"} and isinstance(item.get("partial"), str):
        return []  # PartialResult(): a guess whose words come again, timed, in the next Result()
    text = item.get("text", item.get("partial"))
    return [] if item and set(item) <= {"text", "partial"} and isinstance(text, str) and not text.strip() else None


def _read_pipeline_chunks(chunks: list[dict[str, Any]]) -> Read:
    """transformers' pipeline("automatic-speech-recognition", return_timestamps="word"): chunks[] of
    {"text", "timestamp": [start, end]}; the end of the last chunk may be null."""
    words: list[RawWord] = []
    notes: list[str] = []
    for c, chunk in enumerate(chunks):
        where = f"chunk {c}"
        text, span = word_text(chunk.get("text", ""), f'"text" of {where}'), chunk.get("timestamp")
        if not (isinstance(span, list) and len(span) == 2):
            raise InvalidTranscript(f'{where} of the pipeline output has no "timestamp": [start, end]; run the '
                                    'pipeline with return_timestamps="word".')
        if _untimed(span[0]) or _untimed(span[1]):
            which = "end" if not _untimed(span[0]) else "start"
            notes.append(f'"{shortened(text)}" ({where}) has no {which} time and was skipped')
        elif text:
            words.append(RawWord(text, seconds(span[0], f"start of {where}"), seconds(span[1], f"end of {where}"), where))
    if holds_phrases(w.word for w in words):
        raise InvalidTranscript('The pipeline output times phrases, not words; run it with return_timestamps="word".')
    return "transformers-chunks", words, notes


def _read_aeneas(fragments: list[dict[str, Any]]) -> Read:
    """aeneas sync map: fragments[] of {"begin", "end", "lines": [text]} (times as strings of seconds). A
    multilevel map (paragraphs, sentences, words) nests the finer fragments in "children": the finest are read."""
    words = []
    for f, fragment in _finest(fragments, "fragment "):
        where = f"fragment {f}"
        lines = fragment.get("lines", [])
        if not isinstance(lines, list):
            raise InvalidTranscript(f'{where} of the aeneas sync map has "lines": {shortened(repr(lines))}; each '
                                    'fragment holds "lines": [text, ...]. Send the map as aeneas wrote it.')
        text = " ".join(part for line in lines if (part := word_text(line, f"a line of {where}")))
        if text:
            words.append(RawWord(text, seconds(fragment.get("begin"), f"begin of {where}"),
                                 seconds(fragment.get("end"), f"end of {where}"), where))
    if holds_phrases(w.word for w in words):
        raise InvalidTranscript("The aeneas sync map times phrases, not words; synchronise one word a line "
                                "(aeneas's word-level task: one word per line of the text file).")
    return "aeneas-json", words, []


def _finest(fragments: list[dict[str, Any]], path: str, depth: int = 0) -> list[tuple[str, dict[str, Any]]]:
    """(place, fragment) of every fragment without children, in order; three levels are all aeneas writes."""
    found = []
    for f, fragment in enumerate(fragments):
        children = fragment.get("children")
        if isinstance(children, list) and children and depth < 3:
            found += _finest(_dicts(children, f'"children" of {path}{f}'), f"{path}{f}.", depth + 1)
        else:
            found.append((f"{path}{f}".removeprefix("fragment "), fragment))
    return found


def _read_google(results: list[dict[str, Any]]) -> Read:
    notes: list[str] = []
    if not results:
        return "google-asr-json", [], notes
    chosen = results
    last = results[-1].get("alternatives")
    last_words = last[0].get("words") if isinstance(last, list) and last and isinstance(last[0], dict) else None
    last_words = last_words if isinstance(last_words, list) else []
    if len(results) > 1 and any(isinstance(w, dict) and any(k in w for k in _DIARISATION_KEYS) for w in last_words):
        # With diarisation Google repeats every word, with speaker tags, in the final result.
        chosen = results[-1:]
        notes.append("speaker diarisation found: only the final result, which repeats all words, was used")
    by_channel: dict[str, tuple[list[RawWord], list[str]]] = {}
    timed = False
    for r, result in enumerate(chosen):
        # Each channel of a multichannel recording (enableSeparateRecognitionPerChannel) has its own results.
        words, channel_notes = by_channel.setdefault(str(result.get("channelTag", 1)), ([], []))
        alternatives = _dicts(result.get("alternatives", []), f'"alternatives" of result {r}')
        if not alternatives:
            continue
        # The first alternative is the recogniser's best guess; the others are rivals for the same audio.
        for w, item in enumerate(_dicts(alternatives[0].get("words", []), f'"words" of result {r}')):
            where = f"result {r} word {w}"
            word = word_text(item.get("word", ""), f'"word" of {where}')
            # Protobuf JSON leaves out fields equal to zero, so a missing time is 0 s; a result in which no
            # word has either time was made without word times (only "confidence", say).
            timed = timed or any(k in item for k in _GOOGLE_START + _GOOGLE_END)
            start = seconds(next((item[k] for k in _GOOGLE_START if k in item), 0.0), f"start of {where}")
            end = seconds(next((item[k] for k in _GOOGLE_END if k in item), 0.0), f"end of {where}")
            if not word:
                channel_notes.append(f"{where} is empty and was skipped")
                continue
            words.append(RawWord(word, start, end, where))
    words, channel_notes = most_words(by_channel)
    if not timed and (words or any(isinstance(a, dict) and str(a.get("transcript", "")).strip()
                                   for result in chosen for a in result.get("alternatives", []) or [])):
        raise InvalidTranscript("The Google Speech-to-Text result has the text but no word times; ask for them "
                                '(v1: "enableWordTimeOffsets": true in the config; v2: features.enableWordTimeOffsets).')
    return "google-asr-json", words, notes + channel_notes


def _google_v2_results(files: dict[str, Any]) -> list[dict[str, Any]]:
    """The recognition results of a v2 batchRecognize response (``results`` keyed by audio URI)."""
    results: list[dict[str, Any]] = []
    for uri, item in files.items():
        holder = item.get("inlineResult", item) if isinstance(item, dict) else None
        transcript = holder.get("transcript") if isinstance(holder, dict) else None
        if not isinstance(transcript, dict):
            why = ("its results were written to " + str(item["uri"])) if isinstance(item, dict) and "uri" in item \
                else ("Google reports an error for it: " + str(item["error"])[:200]) if isinstance(item, dict) \
                and "error" in item else "it holds no transcript"
            raise InvalidTranscript(f"The Google batch response has no words for {str(uri)[:100]}: {why}. Send the "
                                    "transcript file itself (with word times: enableWordTimeOffsets).")
        results += _dicts(transcript.get("results", []), f'"results" of {str(uri)[:100]}')
    return results


def _read_gentle(items: list[dict[str, Any]]) -> Read:
    words: list[RawWord] = []
    notes: list[str] = []
    for i, item in enumerate(items):
        word = word_text(item.get("word", ""), f'"word" of word {i}')
        case = item.get("case")
        if case != "success" or "start" not in item or "end" not in item:
            notes.append(f'"{word}" (word {i}) was not aligned by Gentle ({case}) and has no times; it was skipped')
            continue
        if word:
            words.append(RawWord(word, seconds(item["start"], f"start of word {i}"), seconds(item["end"], f"end of word {i}"), f"word {i}"))
    if notes and not words:
        raise InvalidTranscript(f"Gentle aligned none of the transcript's {len(notes)} words to the audio ({notes[0]}); "
                                "check that the transcript belongs to this audio, or leave it out to run on the audio "
                                "alone.")
    return "gentle-json", words, notes


def _read_whisper(document: dict[str, Any]) -> Read:
    # OpenAI's verbose_json puts word times at the top ("words") beside segments that have none; WhisperX
    # and the whisper package put them in segments[].words (WhisperX also in "word_segments").
    key = next((k for k in ("words", "word_segments") if isinstance(document.get(k), list)), None)
    if key is not None:
        located = [(f"word {w}", item) for w, item in enumerate(_dicts(document[key], f'"{key}"'))]
    else:
        segments = _dicts(document.get("segments"), '"segments"')
        if segments and not any(s.get("words") is not None for s in segments):
            raise InvalidTranscript(
                "The Whisper JSON has segments but no word times; run Whisper or faster-whisper with "
                "word_timestamps=True, call the "
                'OpenAI API with response_format="verbose_json" and timestamp_granularities=["word"], or use WhisperX.'
            )
        located = [(f"segment {s} word {w}", item) for s, seg in enumerate(segments) for w, item in enumerate(_dicts(seg.get("words") or [], f"words of segment {s}"))]
    words: list[RawWord] = []
    notes: list[str] = []
    for where, item in located:
        word = word_text(item.get("word", item.get("text", "")), f"the word of {where}")
        if any(_untimed(item.get(key)) for key in ("start", "end")):
            # WhisperX cannot align numerals and some symbols; they come without times, or with null or NaN.
            notes.append(f'"{word}" ({where}) has no times and was skipped')
            continue
        if word:
            words.append(RawWord(word, seconds(item["start"], f"start of {where}"), seconds(item["end"], f"end of {where}"), where))
    return "whisper-json", words, notes


def _untimed(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))
