"""Readers of each transcript format: content in, raw timed words and notes out (validation is the caller's).

Each reader returns ``(format_name, words, notes)``; ``notes`` say what was skipped and why, so a user can see
that a Gentle word was not aligned or that Whisper left a numeral without times.
"""

from __future__ import annotations

import math
import re
from typing import Any

from app.errors import InvalidTranscript
from app.speech import transcript_services as services
from app.speech.transcripts import RawWord
from app.speech.transcripts import seconds as _seconds

Read = tuple[str, list[RawWord], list[str]]

SUPPORTED = (
    'the service JSON [{"word", "start", "end"}], Google ASR / GENEA 2020 JSON (alternatives[].words[]), '
    "GENEA 2022/23 TSV (start<TAB>end<TAB>word), Gentle JSON, Whisper / WhisperX JSON, AWS Transcribe, Rev.ai, "
    "Deepgram or AssemblyAI JSON, a Praat TextGrid (text format), or SRT/WebVTT with one word per cue"
)
# Google writes durations as "1.500s"; protobuf JSON may also give {"seconds": "1", "nanos": 500000000}.
_GOOGLE_START = ("start_time", "startTime", "startOffset", "start_offset")
_GOOGLE_END = ("end_time", "endTime", "endOffset", "end_offset")
_DIARISATION_KEYS = ("speakerTag", "speaker_tag", "speakerLabel", "speaker_label")
# Interval labels that aligners write for silence rather than for a word.
_SILENCE_LABELS = frozenset({"", "sil", "sp", "<sil>", "<eps>", "<p:>", "#"})


def _text(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise InvalidTranscript(f"{what} is {value!r}; the word must be a string.")
    return value.strip()  # Whisper writes " word" with its leading space


def _dicts(items: object, what: str) -> list[dict[str, Any]]:
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise InvalidTranscript(f"{what} must be a list of objects; the transcript should be one of {SUPPORTED}.")
    return items


def read_json(document: object) -> Read:
    """Dispatch a parsed JSON document to its format by the keys it has."""
    if isinstance(document, list):
        if not document:
            return "service-json", [], []
        items = _dicts(document, "The top-level list")
        if all("alternatives" in item for item in items):
            return _read_google(items)
        if all("word" in item for item in items):
            return _read_service(items)
    elif isinstance(document, dict):
        if isinstance(document.get("response"), dict):  # a long-running recognize operation
            document = document["response"]
        for test, read in ((services.is_aws, services.read_aws), (services.is_deepgram, services.read_deepgram),
                           (services.is_revai, services.read_revai), (services.is_assemblyai, services.read_assemblyai)):
            if test(document):
                return read(document)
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
        word = _text(item["word"], f'"word" of item {i}')
        start = _seconds(item["start"], f'"start" of item {i}')
        end = _seconds(item["end"], f'"end" of item {i}')
        if not word:
            notes.append(f"item {i} has an empty word and was skipped")
            continue
        words.append(RawWord(word, start, end, f"item {i}"))
    return "service-json", words, notes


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
    words: list[RawWord] = []
    for r, result in enumerate(chosen):
        alternatives = _dicts(result.get("alternatives", []), f'"alternatives" of result {r}')
        if not alternatives:
            continue
        # The first alternative is the recogniser's best guess; the others are rivals for the same audio.
        for w, item in enumerate(_dicts(alternatives[0].get("words", []), f'"words" of result {r}')):
            where = f"result {r} word {w}"
            word = _text(item.get("word", ""), f'"word" of {where}')
            # Protobuf JSON leaves out fields equal to zero, so a missing time is 0 s.
            start = _seconds(next((item[k] for k in _GOOGLE_START if k in item), 0.0), f"start of {where}")
            end = _seconds(next((item[k] for k in _GOOGLE_END if k in item), 0.0), f"end of {where}")
            if not word:
                notes.append(f"{where} is empty and was skipped")
                continue
            words.append(RawWord(word, start, end, where))
    return "google-asr-json", words, notes


def _read_gentle(items: list[dict[str, Any]]) -> Read:
    words: list[RawWord] = []
    notes: list[str] = []
    for i, item in enumerate(items):
        word = _text(item.get("word", ""), f'"word" of word {i}')
        case = item.get("case")
        if case != "success" or "start" not in item or "end" not in item:
            notes.append(f'"{word}" (word {i}) was not aligned by Gentle ({case}) and has no times; it was skipped')
            continue
        if word:
            words.append(RawWord(word, _seconds(item["start"], f"start of word {i}"), _seconds(item["end"], f"end of word {i}"), f"word {i}"))
    return "gentle-json", words, notes


def _read_whisper(document: dict[str, Any]) -> Read:
    # OpenAI's verbose_json puts word times at the top ("words") beside segments that have none; WhisperX
    # and the whisper package put them in segments[].words (WhisperX also in "word_segments").
    key = next((k for k in ("words", "word_segments") if isinstance(document.get(k), list)), None)
    if key is not None:
        located = [(f"word {w}", item) for w, item in enumerate(_dicts(document[key], f'"{key}"'))]
    else:
        segments = _dicts(document.get("segments"), '"segments"')
        if segments and not any("words" in s for s in segments):
            raise InvalidTranscript(
                "The Whisper JSON has segments but no word times; run Whisper with word_timestamps=True, call the "
                'OpenAI API with response_format="verbose_json" and timestamp_granularities=["word"], or use WhisperX.'
            )
        located = [(f"segment {s} word {w}", item) for s, seg in enumerate(segments) for w, item in enumerate(_dicts(seg.get("words", []), f"words of segment {s}"))]
    words: list[RawWord] = []
    notes: list[str] = []
    for where, item in located:
        word = _text(item.get("word", item.get("text", "")), f"the word of {where}")
        if "start" not in item or "end" not in item:
            # WhisperX cannot align numerals and some symbols; they come without times.
            notes.append(f'"{word}" ({where}) has no times and was skipped')
            continue
        if word:
            words.append(RawWord(word, _seconds(item["start"], f"start of {where}"), _seconds(item["end"], f"end of {where}"), where))
    return "whisper-json", words, notes


def read_tsv(text: str) -> Read:
    """GENEA 2022/23 TSV: ``start<TAB>end<TAB>word`` per line; a header line and blank lines are tolerated."""
    words: list[RawWord] = []
    notes: list[str] = []
    seen_content = extra_noted = False
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        fields = [f.strip() for f in line.rstrip("\t\r\n ").split("\t")] if "\t" in line else line.split(None, 2)
        if len(fields) >= 2 and all(_COMMA_DECIMAL.fullmatch(f) for f in fields[:2]):
            raise InvalidTranscript(
                f'Line {number} of the TSV transcript writes times with a decimal comma ("{fields[0]}"); '
                "write them with a decimal point, e.g. 1.25."
            )
        try:
            start, end = float(fields[0]), float(fields[1])
        except (ValueError, IndexError) as exc:
            if not seen_content and not any(c.isdigit() for c in line) and ("\t" in line or "start" in line.lower()):
                seen_content = True  # a header such as "start\tend\tword"
                continue
            if not seen_content:
                raise InvalidTranscript(f"The transcript is not in a known format; send {SUPPORTED}.") from exc
            raise InvalidTranscript(
                f'Line {number} of the TSV transcript ("{line.strip()[:60]}") does not start with two times; '
                f"write start<TAB>end<TAB>word with times in seconds, or send one of {SUPPORTED}."
            ) from exc
        seen_content = True
        # A tab-separated file's third column is the word; further columns (speaker, confidence) are not.
        word = (fields[2] if "\t" in line else " ".join(fields[2:])).strip() if len(fields) > 2 else ""
        if "\t" in line and len(fields) > 3 and not extra_noted:
            notes.append(f"line {number} has {len(fields)} columns: the word was read from the third, the rest ignored")
            extra_noted = True
        if not word:
            notes.append(f"line {number} has no word and was skipped")
            continue
        words.append(RawWord(word, start, end, f"line {number}"))
    return "genea-tsv", words, notes


_COMMA_DECIMAL = re.compile(r"\d+,\d+")


def is_textgrid(text: str) -> bool:
    head = text[:200]
    return 'Object class = "TextGrid"' in head or ('"ooTextFile"' in head and '"TextGrid"' in head)


# Long and short TextGrids hold the same sequence of values; labels ("xmin =") and indices ("[3]") are noise.
_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<exists>|<absent>)|\[\s*\d*\s*\]|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)')


def read_textgrid(text: str) -> Read:
    """Praat TextGrid (long or short text format): the word tier's non-silent intervals."""
    values: list[str | float] = []
    for match in _TOKEN.finditer(text):
        string, flag, number = match.groups()
        if string is not None:
            values.append(string.replace('""', '"'))
        elif flag is not None:
            values.append(flag)
        elif number is not None:
            values.append(float(number))
    position = 2  # after "ooTextFile" "TextGrid"

    def take(kind: type) -> Any:
        nonlocal position
        if position >= len(values) or not isinstance(values[position], kind):
            raise InvalidTranscript(f"The TextGrid is cut short or malformed near value {position}; save it again from Praat or the aligner as a text TextGrid.")
        position += 1
        return values[position - 1]

    def count() -> int:
        value = take(float)
        if not (math.isfinite(value) and 0 <= value <= len(values)):
            raise InvalidTranscript(f"The TextGrid gives {value:g} as a count of tiers or intervals; save it again from Praat or the aligner.")
        return int(value)

    take(float), take(float)
    tiers: list[tuple[str, list[tuple[float, float, str]]]] = []
    if take(str) == "<exists>":
        for _ in range(count()):
            tier_class, name = take(str), take(str)
            take(float), take(float)
            count_ = count()
            if tier_class == "IntervalTier":
                tiers.append((name, [(take(float), take(float), take(str)) for _ in range(count_)]))
            else:  # TextTier: points, no durations, so it cannot hold words
                for _ in range(count_):
                    take(float), take(str)
    if not tiers:
        raise InvalidTranscript("The TextGrid has no interval tier; it needs a word tier such as Montreal Forced Aligner's \"words\".")
    word_tiers = [t for t in tiers if t[0].strip().lower().endswith(("words", "word"))]
    candidates = word_tiers or [t for t in tiers if "phone" not in t[0].lower()] or tiers
    name, intervals = candidates[0]
    notes = [f'tier "{n}" was ignored; words were read from tier "{name}"' for n, _ in tiers if n != name]
    words = [
        RawWord(label.strip(), xmin, xmax, f'tier "{name}" interval {i + 1}')
        for i, (xmin, xmax, label) in enumerate(intervals)
        if label.strip().lower() not in _SILENCE_LABELS and math.isfinite(xmin)
    ]
    return "textgrid", words, notes
