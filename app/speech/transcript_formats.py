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
    "GENEA 2022/23 TSV (start<TAB>end<TAB>word), Gentle JSON, Whisper / WhisperX / faster-whisper JSON, AWS "
    "Transcribe, Azure Speech, Rev.ai, Deepgram, AssemblyAI, ElevenLabs, Speechmatics, IBM Watson, Vosk or "
    "whisper.cpp JSON, a Praat TextGrid (text format) or Montreal "
    "Forced Aligner JSON, a CTM file (Kaldi, NeMo), or SRT/WebVTT with one word per cue"
)
# Google writes durations as "1.500s"; protobuf JSON may also give {"seconds": "1", "nanos": 500000000}.
_GOOGLE_START = ("start_time", "startTime", "startOffset", "start_offset")
_GOOGLE_END = ("end_time", "endTime", "endOffset", "end_offset")
_DIARISATION_KEYS = ("speakerTag", "speaker_tag", "speakerLabel", "speaker_label")
# Interval labels that aligners write for silence rather than for a word.
# Silence and the aligners' and recognisers' tokens for unknown speech or noise: none is a word the text encoder
# could read (MFA's "spn", Kaldi's "<unk>", "[noise]").
_SILENCE_LABELS = frozenset({"", "sil", "sp", "<sil>", "<eps>", "<p:>", "#", "spn", "<unk>", "<spn>", "[unk]",
                             "<noise>", "[noise]", "[laughter]", "<v-noise>"})


def _text(value: object, what: str) -> str:
    if not isinstance(value, str):
        raise InvalidTranscript(f"{what} is {value!r}; the word must be a string.")
    return value.strip()  # Whisper writes " word" with its leading space


def _dicts(items: object, what: str) -> list[dict[str, Any]]:
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise InvalidTranscript(f"{what} must be a list of objects; the transcript should be one of {SUPPORTED}.")
    return items


def read_json(document: object) -> Read:
    """Dispatch a parsed JSON document to its format by the keys it has.

    A recogniser's result that holds text but not one timed word gets a note that says so: the motion then
    follows the audio alone, and the client is told why (a hallucination on silence is not refused).
    """
    fmt, words, notes = _read_json_layout(document)
    text = _spoken_text(document) if not words and not notes else None
    if text:
        notes = [f'the transcript holds text ("{text[:40]}") but no word with its own times, so none was used; '
                 f"ask the recogniser for word timestamps{_WORD_TIMES_HINT.get(fmt, '')}"]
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
        items = _dicts(document, "The top-level list")
        if all("alternatives" in item for item in items):
            return _read_google(items)
        if all("word" in item for item in items):
            return _read_service(items)
        if all("words" in item for item in items):  # faster-whisper: [asdict(segment) for segment in segments]
            return _read_whisper({"segments": items})
        if all("NBest" in item for item in items):  # Azure Speech SDK: one detailed result per utterance
            return services.read_azure({"recognizedPhrases": items})
        if any(isinstance(item.get("result"), list) for item in items) and all(  # Vosk: a result per utterance,
                isinstance(item.get("result"), list) or item.get("text") == "" for item in items):  # none if silent
            return _read_vosk([word for item in items for word in item.get("result", [])])
    elif isinstance(document, dict):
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
        if isinstance(document.get("result"), list):  # Vosk / Kaldi recognizer with SetWords(True)
            return _read_vosk(document["result"])
        if isinstance(document.get("tiers"), dict):
            return _read_mfa_json(document["tiers"])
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
        word = _text(item["word"], f'"word" of item {i}')
        start = _seconds(item["start"], f'"start" of item {i}')
        end = _seconds(item["end"], f'"end" of item {i}')
        if not word:
            notes.append(f"item {i} has an empty word and was skipped")
            continue
        words.append(RawWord(word, start, end, f"item {i}"))
    return "service-json", words, notes


def _read_vosk(items: object) -> Read:
    """Vosk: result[] of {"word", "start", "end", "conf"}, the service's own word layout; its "[unk]" is no word."""
    _, words, notes = _read_service(_dicts(items, '"result"'))
    known = [w for w in words if w.word.strip().lower() not in _SILENCE_LABELS]
    if len(known) < len(words):
        notes.append(f"{len(words) - len(known)} unknown-speech or noise tokens ([unk]) were skipped")
    return "vosk-json", known, notes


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
    if not words and any(isinstance(a, dict) and str(a.get("transcript", "")).strip()
                         for result in chosen for a in result.get("alternatives", []) or []):
        raise InvalidTranscript("The Google Speech-to-Text result has the text but no word times; ask for them "
                                '(v1: "enableWordTimeOffsets": true in the config; v2: features.enableWordTimeOffsets).')
    return "google-asr-json", words, notes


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
        word = _text(item.get("word", item.get("text", "")), f"the word of {where}")
        if any(_untimed(item.get(key)) for key in ("start", "end")):
            # WhisperX cannot align numerals and some symbols; they come without times, or with null or NaN.
            notes.append(f'"{word}" ({where}) has no times and was skipped')
            continue
        if word:
            words.append(RawWord(word, _seconds(item["start"], f"start of {where}"), _seconds(item["end"], f"end of {where}"), where))
    return "whisper-json", words, notes


def _untimed(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _read_mfa_json(tiers: dict[str, Any]) -> Read:
    """Montreal Forced Aligner JSON (``--output_format json``): tiers.{words, phones}.entries[[start, end, label]]."""
    named = [(name, tier) for name, tier in tiers.items() if isinstance(tier, dict)]
    name, tier = _word_tier(named)
    entries = tier.get("entries")
    if not isinstance(entries, list) or not all(isinstance(e, list) and len(e) >= 3 for e in entries):
        raise InvalidTranscript(f'Tier "{name}" of the aligner JSON must hold entries [start, end, "word"]; '
                                "send the file as the aligner wrote it.")
    notes = [f'tier "{n}" was ignored; words were read from tier "{name}"' for n, _ in named if n != name]
    words = []
    for i, (start, end, label, *_) in enumerate(entries):
        label = _text(label, f'entry {i} of tier "{name}"')
        if label.lower() not in _SILENCE_LABELS:
            where = f'tier "{name}" entry {i}'
            words.append(RawWord(label, _seconds(start, f"start of {where}"), _seconds(end, f"end of {where}"), where))
    return "mfa-json", words, notes


def _is_phone_tier(name: str) -> bool:
    """A tier named for phones or segments, never read as words."""
    return "phon" in name.lower() or "segment" in name.lower()


def _word_tier(tiers: list[tuple[str, Any]]) -> tuple[str, Any]:
    """The tier that holds words: named so (words, word, ortho, ...), else the first not named for phones."""
    if not tiers:
        raise InvalidTranscript("The transcript has no tier; it needs a word tier such as Montreal Forced Aligner's "
                                '"words".')
    lowered = [name.strip().lower() for name, _ in tiers]
    # In order of trust: named for words; an orthographic tier (which may hold phrases, so only when no tier
    # is named for words); any tier not named for phones.
    word_names = ("words", "word", "wrd", "mot", "mots", "wort", "wörter", "woerter", "palabras", "parole", "tokens")
    for fits in (lambda n: n.endswith(word_names), lambda n: n.startswith(("ortho", "ort", "transcri")),
                 lambda n: not _is_phone_tier(n)):
        for index, name in enumerate(lowered):
            if fits(name):
                return tiers[index]
    return tiers[0]


def _holds_phrases(intervals: list[tuple[float, float, str]]) -> bool:
    """Most labelled intervals hold several words (a word tier may have the odd "New York")."""
    labels = [label for _, _, label in intervals if label.strip().lower() not in _SILENCE_LABELS]
    return bool(labels) and sum(len(label.split()) > 1 for label in labels) * 2 > len(labels)


def read_tsv(text: str) -> Read:
    """GENEA 2022/23 TSV: ``start<TAB>end<TAB>word`` per line; a header line and blank lines are tolerated.

    Also read: Audacity label tracks (their spectral-selection lines start with a backslash) and CTM
    (``recording channel start duration word [confidence ...]``, Kaldi and NeMo), told apart by their first
    line. Whisper's own TSV (``start end text`` in milliseconds, one phrase a line) is refused: it has no word times.
    """
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    content = [line for _, line in lines if not line.startswith(";;")]
    if content and _is_whisper_tsv(content):
        raise InvalidTranscript(
            "This is Whisper's TSV output: one phrase a line with times in milliseconds, so the words' times are "
            "unknown. Send Whisper's JSON with word times instead (whisper --word_timestamps True --output_format "
            "json), or WhisperX JSON.")
    if content and _is_ctm(content[0]):
        return _read_ctm(lines)
    words: list[RawWord] = []
    notes: list[str] = []
    seen_content = extra_noted = False
    for number, line in lines:
        if line.startswith("\\"):
            continue  # an Audacity label's spectral selection (low and high frequency), not a word
        fields = [f.strip() for f in line.rstrip("\t\r\n ").split("\t")] if "\t" in line else line.split(None, 2)
        if len(fields) >= 2 and all(_COMMA_DECIMAL.fullmatch(f) for f in fields[:2]):
            raise InvalidTranscript(
                f'Line {number} of the TSV transcript writes times with a decimal comma ("{fields[0]}"); '
                "write them with a decimal point, e.g. 1.25."
            )
        if len(fields) < 2 or not all(_DECIMAL.fullmatch(f) for f in fields[:2]):
            if (not seen_content and not any(c.isdigit() for c in line) and not _is_float(fields[0])
                    and ("\t" in line or "start" in line.lower())):
                seen_content = True  # a header such as "start\tend\tword" (not "nan\tinf\tword")
                continue
            if not seen_content and not ("\t" in line and (any(c.isdigit() for c in fields[0]) or _is_float(fields[0]))):
                raise InvalidTranscript(f"The transcript is not in a known format; send {SUPPORTED}.")
            raise InvalidTranscript(
                f'Line {number} of the TSV transcript ("{line.strip()[:60]}") does not start with two times; '
                f"write start<TAB>end<TAB>word with times in seconds, or send one of {SUPPORTED}."
            )
        start, end = (_seconds(f, f"the {which} time on line {number}") for f, which in zip(fields, ("start", "end")))
        seen_content = True
        # A tab-separated file's third column is the word; further columns (speaker, confidence) are not.
        word = (fields[2] if "\t" in line else " ".join(fields[2:])).strip() if len(fields) > 2 else ""
        rest = word.split()
        if "\t" not in line and len(rest) == 2 and _DECIMAL.fullmatch(rest[1]):  # "start end word confidence"
            word = rest[0]
            if not extra_noted:
                notes.append(f"line {number} ends with a number after the word: read as a confidence and ignored")
                extra_noted = True
        if "\t" in line and len(fields) > 3 and not extra_noted:
            notes.append(f"line {number} has {len(fields)} columns: the word was read from the third, the rest ignored")
            extra_noted = True
        if not word:
            notes.append(f"line {number} has no word and was skipped")
            continue
        words.append(RawWord(word, start, end, f"line {number}"))
    return "genea-tsv", words, notes


# A plain decimal time: no underscores, hex, "inf" or "nan", which float() would also take. Each digit can be
# matched one way only (no "\d+\.?\d*"), so a long run of digits costs linear time, not quadratic.
_DECIMAL = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _is_whisper_tsv(lines: list[str]) -> bool:
    """``start end text`` header, then integer milliseconds and a phrase: ``whisper --output_format tsv``."""
    if lines[0].strip().lower().split() != ["start", "end", "text"] or len(lines) < 2:
        return False
    fields = [f.strip() for f in lines[1].split("\t")]
    # Integer milliseconds (a phrase, or a time past 100 that seconds would hardly be in a word's first line).
    return (len(fields) >= 3 and fields[0].isdigit() and fields[1].isdigit()
            and (" " in fields[2] or int(fields[1]) >= 100))


def _is_ctm(line: str) -> bool:
    """``recording channel start duration word ...``: the third and fourth fields are times, the fifth a word."""
    fields = line.split()
    # The recording id is a name (a TSV or label track starts with a time), so the word may be a numeral: "2024".
    # Some writers separate the fields with tabs; a tab-separated line that starts with a time is a TSV.
    return (len(fields) >= 5 and bool(_DECIMAL.fullmatch(fields[2])) and bool(_DECIMAL.fullmatch(fields[3]))
            and not (_DECIMAL.fullmatch(fields[0]) and ("\t" in line or _DECIMAL.fullmatch(fields[4]))))


def _read_ctm(lines: list[tuple[int, str]]) -> Read:
    """CTM: one word a line with its start and duration; ``;;`` comment lines are skipped.

    A CTM may hold several recordings or channels (two speakers of a call); the words of the first are read, as
    one recording's motion is made from one voice, and the others are named in a note.
    """
    words: list[RawWord] = []
    sources: dict[tuple[str, str], int] = {}
    for number, line in lines:
        if line.startswith(";;"):
            continue
        fields = line.split()
        if len(fields) < 5:
            raise InvalidTranscript(f'Line {number} of the CTM file ("{line.strip()[:60]}") does not have the '
                                    "fields recording, channel, start, duration and word.")
        for value, what in ((fields[2], "start"), (fields[3], "duration")):
            if not _DECIMAL.fullmatch(value):
                raise InvalidTranscript(f'The {what} on line {number} of the CTM file is "{value[:40]}"; CTM times '
                                        "are seconds written with a decimal point, e.g. 1.25.")
        source = (fields[0], fields[1])
        sources[source] = sources.get(source, 0) + 1
        if source != next(iter(sources)):
            continue
        where = f"line {number}"
        start = _seconds(fields[2], f"the start on {where}")
        if fields[4].lower() not in _SILENCE_LABELS:
            words.append(RawWord(fields[4], start, start + _seconds(fields[3], f"the duration on {where}"), where))
    first, *others = sources
    notes = [f"the CTM holds {len(sources)} recordings or channels: words were read from {' '.join(first)}; "
             + ", ".join(f"{' '.join(o)} ({sources[o]} words)" for o in others[:5]) + " were not"] if others else []
    return "ctm", words, notes


_COMMA_DECIMAL = re.compile(r"\d+,\d+")


def is_textgrid(text: str) -> bool:
    head = text[:200]
    # Praat's short format once began "ooTextFile short" (File type = "ooTextFile short" / "TextGrid").
    return 'Object class = "TextGrid"' in head or _CHRONOLOGICAL in head or (
        ('"ooTextFile"' in head or '"ooTextFile short"' in head) and '"TextGrid"' in head)


_CHRONOLOGICAL = '"Praat chronological TextGrid text file"'
# Long and short TextGrids hold the same sequence of values; labels ("xmin =") and indices ("[3]") are noise.
# Every alternative matches a given text one way only, so hostile input cannot make the scan quadratic.
# Outside a string, "!" starts a comment to the end of the line (the chronological format writes them).
_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<exists>|<absent>)|\[\s*(?:\d+\s*)?\]|!.*|(' + _DECIMAL.pattern + ")")

Tiers = list[tuple[str, list[tuple[float, float, str]]]]


class _Values:
    """The TextGrid's values in order, taken one by one with a check of each one's kind."""

    def __init__(self, text: str) -> None:
        self.values: list[str | float] = []
        for match in _TOKEN.finditer(text):
            string, flag, number = match.groups()
            if string is not None:
                self.values.append(string.replace('""', '"'))
            elif flag is not None:
                self.values.append(flag)
            elif number is not None:
                self.values.append(float(number))
        self.position = 0

    def more(self) -> bool:
        return self.position < len(self.values)

    def take(self, kind: type) -> Any:
        if self.position >= len(self.values) or not isinstance(self.values[self.position], kind):
            raise InvalidTranscript(f"The TextGrid is cut short or malformed near value {self.position}; save it again "
                                    "from Praat or the aligner as a text TextGrid.")
        self.position += 1
        return self.values[self.position - 1]

    def count(self) -> int:
        value = self.take(float)
        if not (math.isfinite(value) and 0 <= value <= len(self.values)):
            raise InvalidTranscript(f"The TextGrid gives {value:g} as a count of tiers or intervals; save it again from "
                                    "Praat or the aligner.")
        return int(value)


def _tiers(values: _Values) -> Tiers:
    """Interval tiers of a long or short text TextGrid."""
    values.take(str), values.take(str)  # "ooTextFile" "TextGrid"
    values.take(float), values.take(float)
    tiers: Tiers = []
    if values.take(str) == "<exists>":
        for _ in range(values.count()):
            tier_class, name = values.take(str), values.take(str)
            values.take(float), values.take(float)
            count_ = values.count()
            if tier_class == "IntervalTier":
                tiers.append((name, [(values.take(float), values.take(float), values.take(str)) for _ in range(count_)]))
            else:  # TextTier: points, no durations, so it cannot hold words
                for _ in range(count_):
                    values.take(float), values.take(str)
    return tiers


def _chronological_tiers(values: _Values) -> Tiers:
    """Interval tiers of Praat's chronological TextGrid: the tiers declared first, then every entry in time
    order as ``tier xmin xmax "text"`` (a point tier's entries have one time)."""
    values.take(str)
    values.take(float), values.take(float)
    declared: list[tuple[bool, str, list[tuple[float, float, str]]]] = []
    for _ in range(values.count()):
        tier_class, name = values.take(str), values.take(str)
        values.take(float), values.take(float)
        declared.append((tier_class == "IntervalTier", name, []))
    while values.more():
        number = values.take(float)
        if not (number.is_integer() and 1 <= number <= len(declared)):
            raise InvalidTranscript(f"An entry of the chronological TextGrid names tier {number:g}, which it does not "
                                    "declare; save it again from Praat.")
        interval, _, entries = declared[int(number) - 1]
        if interval:
            entries.append((values.take(float), values.take(float), values.take(str)))
        else:
            values.take(float), values.take(str)
    return [(name, entries) for interval, name, entries in declared if interval]


def read_textgrid(text: str) -> Read:
    """Praat TextGrid (long, short or chronological text format): the word tier's non-silent intervals."""
    values = _Values(text)
    tiers = _chronological_tiers(values) if _CHRONOLOGICAL in text[:200] else _tiers(values)
    if not tiers:
        raise InvalidTranscript("The TextGrid has no interval tier; it needs a word tier such as Montreal Forced Aligner's \"words\".")
    name, intervals = _word_tier(tiers)
    if _holds_phrases(intervals):  # an utterance or sentence tier: its words' own times are unknown
        single = [(n, i) for n, i in tiers if not _holds_phrases(i) and not _is_phone_tier(n) and
                  any(label.strip().lower() not in _SILENCE_LABELS for _, _, label in i)]
        if not single:
            example = next(label.strip() for _, _, label in intervals if len(label.split()) > 1)
            raise InvalidTranscript(
                f'Tier "{name}" of the TextGrid times whole phrases ("{example[:40]}"), not single words, so the words\' '
                "times are unknown. Align the audio for a word tier (Montreal Forced Aligner, WebMAUS, Gentle).")
        name, intervals = single[0]
    notes = [f'tier "{n}" was ignored; words were read from tier "{name}"' for n, _ in tiers if n != name]
    if "phon" in name.lower():
        notes.append(f'no tier is named for words; tier "{name}" was read as words')
    words = [
        RawWord(label.strip(), xmin, xmax, f'tier "{name}" interval {i + 1}')
        for i, (xmin, xmax, label) in enumerate(intervals)
        if label.strip().lower() not in _SILENCE_LABELS and math.isfinite(xmin)
    ]
    unreadable = sum(not math.isfinite(xmin) and label.strip().lower() not in _SILENCE_LABELS
                     for xmin, _, label in intervals)
    if unreadable:
        notes.append(f"{unreadable} intervals of tier \"{name}\" start at a time too large to read and were skipped")
    return "textgrid", words, notes
