"""Timed transcripts in the formats people actually have, parsed into one list of words.

Formats are detected from the content, not from a file name, because the API receives a form field:
the service's JSON ``[{"word","start","end"}]``, GENEA 2020 / Google ASR JSON, GENEA 2022/23 TSV, Gentle
JSON, Whisper / WhisperX JSON, Praat TextGrid (Montreal Forced Aligner), the JSON of AWS Transcribe, Rev.ai,
Deepgram and AssemblyAI, and word-level SRT / WebVTT. The readers live beside it: JSON in
:mod:`app.speech.transcript_formats` (recognisers' own layouts in :mod:`~app.speech.transcript_services`),
TextGrid and aligner tiers in :mod:`~app.speech.transcript_tiers`, TSV and CTM in
:mod:`~app.speech.transcript_tables`, SRT and WebVTT in :mod:`~app.speech.transcript_subtitles`, all standing on
:mod:`~app.speech.timed_words`; this module decodes, detects and validates.

Ordering rule: words may arrive unsorted (ASR results concatenated in any order), so they are sorted by
start time; but two words that overlap by more than :data:`OVERLAP_TOLERANCE` after sorting are an error,
because one frame cannot show two words and an overlap means the times are wrong.
"""

from __future__ import annotations

import codecs
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from email.message import Message

from app.errors import InvalidTranscript, OverLimit, shortened
from app.speech import transcript_formats as formats
from app.speech import transcript_subtitles as subtitles
from app.speech import transcript_tables as tables
from app.speech import transcript_tiers as tiers
from app.speech.timed_words import MAX_WORD_CHARS, OVERLAP_TOLERANCE, SUPPORTED, RawWord, spoken_words

# A word may end this far past the audio (aligner padding, rounding of the last word) and is clamped.
END_OVERRUN_TOLERANCE = 0.5


@dataclass(frozen=True)
class Word:
    """One spoken word and its time span in seconds from the start of the audio."""

    word: str
    start: float
    end: float


@dataclass(frozen=True)
class Transcript:
    """Words sorted by start time; ``skipped`` holds notes on what was dropped and why."""

    words: tuple[Word, ...]
    format: str
    skipped: tuple[str, ...] = ()


# A long-format TextGrid spends about five lines on an interval, and its phone tier holds three or four
# intervals a word: forty lines a word is more than any format needs.
LINES_PER_WORD = 40
# Fast speech is 4–6 words a second; twice the fastest, plus a few for fillers, is no real transcript.
MAX_WORDS_PER_SECOND = 12
WORDS_SLACK = 20


_LONE_SURROGATE = re.compile("[\ud800-\udfff]")  # half a UTF-16 pair: not text, nothing encodes it


# Charsets HTTP libraries put on text they did not encode themselves (Java's once defaulted to ISO-8859-1): bytes
# declared so that are valid UTF-8 with non-ASCII characters in them are UTF-8, which Latin-1 text almost never is.
_DEFAULT_LABELS = frozenset({"ascii", "iso8859-1", "cp1252"})


def decode_text(data: bytes | str) -> tuple[str, list[str]]:
    """Bytes to text: UTF-8 (BOM or not), UTF-16 (Praat's choice) or UTF-32 with a BOM, else Windows-1252 with a note.
    (A charset the client declares is applied before, by :func:`as_declared`.)"""
    if isinstance(data, str):  # a form field: already text, but it may carry lone surrogates
        return _LONE_SURROGATE.sub("\ufffd", data.removeprefix("\ufeff")), []
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data.startswith((b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff")):  # before UTF-16, whose LE mark it begins with
        try:
            return data.decode("utf-32"), []
        except UnicodeDecodeError as exc:
            raise InvalidTranscript(f"The transcript has a UTF-32 mark but is not valid UTF-32 ({exc}); save it as UTF-8.") from exc
    elif data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            return data.decode("utf-16"), []
        except UnicodeDecodeError as exc:
            raise InvalidTranscript(f"The transcript has a UTF-16 mark but is not valid UTF-16 ({exc}); save it as UTF-8.") from exc
    utf16 = _utf16_without_mark(data)
    if utf16:
        try:
            return data.decode(utf16), [f"the transcript has no byte-order mark but is {utf16.upper()}; it was read so"]
        except UnicodeDecodeError:
            pass
    try:
        return data.decode("utf-8"), []
    except UnicodeDecodeError as exc:
        # Old Windows tools write cp1252; latin-1 decodes any byte, so nothing is rejected for its encoding.
        note = f"the transcript is not valid UTF-8 (byte {exc.start}); it was read as Windows-1252, save it as UTF-8 to be sure"
        try:
            return data.decode("cp1252"), [note]
        except UnicodeDecodeError:
            return data.decode("latin-1"), [note.replace("Windows-1252", "Latin-1")]


def as_declared(data: bytes, content_type: str | None) -> bytes | str:
    """A transcript as its client declared it: the text in the charset its Content-Type names, where the
    detection of :func:`decode_text` would not read it as meant; else the bytes as they are."""
    message = Message()
    message["content-type"] = content_type or ""
    charset = message.get_param("charset")
    if not isinstance(charset, str) or not charset:
        return data
    try:
        codec = codecs.lookup(charset).name
    except LookupError:
        raise InvalidTranscript(f"The transcript is declared as charset {shortened(charset)!r}, which is not an "
                                "encoding this service knows; send it as UTF-8 (or declare its real encoding).") from None
    if codec == "utf-8" or (codec in _DEFAULT_LABELS and not data.isascii() and _is_utf8(data)):
        return data
    try:
        return _LONE_SURROGATE.sub("\ufffd", data.decode(codec).removeprefix("\ufeff"))
    except UnicodeDecodeError as exc:
        raise InvalidTranscript(f"The transcript is declared as {shortened(charset)!r} but byte {exc.start} is not "
                                f"{shortened(charset)}; send it as UTF-8, or declare the encoding it is in.") from None
    except (LookupError, UnicodeError):  # "rot13", "zlib": codecs that are no text encodings
        raise InvalidTranscript(f"The transcript is declared as charset {shortened(charset)!r}, which is not a text "
                                "encoding; send it as UTF-8 (or declare its real encoding).") from None


def _is_utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _utf16_without_mark(data: bytes) -> str | None:
    """ "utf-16-le" or "-be" when the text's first characters are ASCII with a zero byte beside each."""
    head = data[:200] if len(data) % 2 == 0 else b""
    if len(head) < 4:
        return None
    low, high = head[0::2], head[1::2]
    if not high.strip(b"\x00") and low.strip(b"\x00"):
        return "utf-16-le"
    if not low.strip(b"\x00") and high.strip(b"\x00"):
        return "utf-16-be"
    return None


def transcript_too_large(size: int, limit: int, name: str | None = None) -> OverLimit:
    """The refusal of a transcript over GESTURE_MAX_TRANSCRIPT_BYTES, for a request's part or a job's."""
    which = f"The transcript {name!r}" if name else "The transcript"
    return OverLimit(f"{which} is {size} bytes, over the limit of {limit} (GESTURE_MAX_TRANSCRIPT_BYTES); send a "
                     "shorter one.", limit=limit)


def parse_transcript(data: bytes | str, *, duration: float | None = None, max_words: int | None = None) -> Transcript:
    """Parse a transcript in any supported format and check its times against the audio ``duration``.

    The word count is checked as soon as the words are read, before any per-word work: a transcript of
    more words than the limit, or far more than ``duration`` seconds of speech can hold, costs milliseconds.
    Its lines are counted before it is read at all: no format spends more than LINES_PER_WORD on a word.
    """
    if isinstance(data, bytes) and data[:4] in (b"RIFF", b"RIFX", b"RF64", b"BW64") and data[8:12] == b"WAVE":
        raise InvalidTranscript("This is a WAV file, not a transcript: send it as the audio (POST /v1/gestures, "
                                "part 'audio'), and its words with their times as the transcript.")
    text, notes = decode_text(data)
    stripped = text.strip()
    if not stripped:
        return Transcript(words=(), format="empty", skipped=tuple(notes))
    if max_words is not None and (lines := stripped.count("\n")) > LINES_PER_WORD * max_words:
        raise OverLimit(f"The transcript has {lines} lines, more than {LINES_PER_WORD} for each of the {max_words} "
                        "words it may hold (GESTURE_MAX_WORDS); split the speech into shorter clips.", limit=max_words)
    fmt, raw, skipped = _read(stripped, text)
    raw, unspoken = spoken_words(raw)
    skipped = [*skipped, *unspoken]
    if max_words is not None and len(raw) > max_words:
        raise OverLimit(f"The transcript has {len(raw)} words; the limit is {max_words}. "
                        "Split the speech into shorter clips.", limit=max_words)
    if duration is not None:
        check_word_rate(len(raw), duration)
    words = validate_words(raw, duration=duration)
    return Transcript(words=words, format=fmt, skipped=_bounded(notes + skipped))


def check_word_rate(count: int, seconds: float) -> None:
    """Refuse ``count`` words for ``seconds`` of speech when that is more than anyone speaks (uploads: the audio's
    length; live input: the audio so far, or the time up to the last word)."""
    if count > MAX_WORDS_PER_SECOND * seconds + WORDS_SLACK:
        raise InvalidTranscript(
            f"The transcript has {count} words for {seconds:.2f} s of audio, more than {MAX_WORDS_PER_SECOND} a second "
            "anyone speaks; check that it belongs to this audio and holds words, not phones or characters.")


MAX_NOTES = 20  # a note per skipped word of a 2-MB transcript would make a reply larger than the upload
MAX_NOTE_CHARS = 300


def _bounded(notes: list[str]) -> tuple[str, ...]:
    """The first notes, each cut to a readable length, and how many more there were."""
    kept = [note if len(note) <= MAX_NOTE_CHARS else note[: MAX_NOTE_CHARS - 1] + "…" for note in notes[:MAX_NOTES]]
    if len(notes) > MAX_NOTES:
        kept.append(f"and {len(notes) - MAX_NOTES} more notes like these")
    return tuple(kept)


def _read(stripped: str, text: str) -> tuple[str, list[RawWord], list[str]]:
    """(format, words, notes) from the reader the text's first characters and keys point to."""
    if stripped[0] in "[{":
        fmt, raw, skipped = formats.read_json(_load_json(stripped))
    elif tiers.is_textgrid(stripped):
        fmt, raw, skipped = tiers.read_textgrid(stripped)
    elif stripped.startswith("<"):
        elan = "ANNOTATION_DOCUMENT" in stripped[:1000]
        raise InvalidTranscript(
            "This is an ELAN .eaf file; export its word tier as tab-delimited text with only the begin time, end "
            "time and annotation, times in ss.msec (File > Export As > Tab-delimited Text), and send that."
            if elan else f"The transcript is XML, which is not one of the formats read; send {SUPPORTED}.")
    elif stripped.startswith("ooBinaryFile"):
        raise InvalidTranscript(
            "The TextGrid is in Praat's binary format; save it as text (Praat: Save as text file…, or "
            "Save as short text file…) and send that."
        )
    elif subtitles.is_subtitles(stripped):
        fmt, raw, skipped = subtitles.read_subtitles(stripped)
    else:
        fmt, raw, skipped = tables.read_tsv(text)
    return fmt, raw, skipped


def _load_json(text: str) -> object:
    """json.loads with every way it fails (syntax, numbers over 4300 digits, nesting too deep) as a 422.

    JSON may escape half of a UTF-16 pair ("\\ud83d", as a tool that cut an emoji in two writes); such lone
    surrogates are not text (nothing can encode them), so each becomes U+FFFD here, where the strings enter.
    """
    try:
        document = _json_values(text)
        return without_lone_surrogates(document) if "\\u" in text else document
    except json.JSONDecodeError as exc:
        raise InvalidTranscript(
            f"The transcript looks like JSON but does not parse: {exc.msg} at line {exc.lineno} column {exc.colno}. "
            "Send valid JSON, or a TSV file with start<TAB>end<TAB>word lines."
        ) from exc
    except (ValueError, RecursionError) as exc:
        raise InvalidTranscript(
            "The transcript JSON has a number with thousands of digits or is nested too deeply to read; "
            'send the words as [{"word", "start", "end"}] with times in seconds.'
        ) from exc


_JSON_SPACE = re.compile(r"[ \t\n\r]*")


def _json_values(text: str) -> object:
    """One JSON document, or objects one after another as the list of them: JSON Lines, or Vosk's results as a
    script that prints each pretty-printed Result() writes them."""
    decoder = json.JSONDecoder()
    first, at = decoder.raw_decode(text, _JSON_SPACE.match(text).end())  # type: ignore[union-attr]
    at = _JSON_SPACE.match(text, at).end()  # type: ignore[union-attr]
    if at == len(text):
        return first
    items = [first]
    while at < len(text):
        if not isinstance(items[-1], dict) or text[at] != "{":
            return json.loads(text)  # not a sequence of objects: json's own "Extra data at line ..." says where
        item, at = decoder.raw_decode(text, at)
        items.append(item)
        at = _JSON_SPACE.match(text, at).end()  # type: ignore[union-attr]
    return items


def without_lone_surrogates(value: object) -> object:
    """Strings of a parsed JSON document with each half of a UTF-16 pair made U+FFFD (nothing can encode it)."""
    if isinstance(value, str):
        return _LONE_SURROGATE.sub("\ufffd", value)
    if isinstance(value, list):
        return [without_lone_surrogates(v) for v in value]
    if isinstance(value, dict):
        return {without_lone_surrogates(k): without_lone_surrogates(v) for k, v in value.items()}
    return value


def _describe(raw: RawWord) -> str:
    """The word as its file places it (``where``: its line, item or cue), not by its index among the words read."""
    return f'the word "{shortened(str(raw.word))}" ({raw.where}, {_time(raw.start)}-{_time(raw.end)} s)'


def _time(value: float) -> str:
    return f"{value:.3f}" if abs(value) < 1e7 else f"{value:.3g}"  # a detail never holds a 300-digit number


def _in_milliseconds(raw: Sequence[RawWord], duration: float) -> bool:
    """Whether times past the audio would be words of it in milliseconds: divided by 1000 they end within the
    audio, near its end, and words are tens of milliseconds long (not a few: seconds of another, longer audio)."""
    last = max(w.end for w in raw) / 1000
    mean_length = sum(w.end - w.start for w in raw) / len(raw) / 1000
    return duration / 10 <= last <= duration + END_OVERRUN_TOLERANCE and mean_length >= 0.03


def validate_words(raw: Sequence[RawWord], *, duration: float | None = None) -> tuple[Word, ...]:
    """Check each word's length and times, sort by start, reject overlaps and times outside the audio; clamp small
    overruns."""
    for index, item in enumerate(raw):
        if len(item.word) > MAX_WORD_CHARS:
            raise InvalidTranscript(f"{_describe(item)} is {len(item.word)} characters long, more than any word "
                                    f"({MAX_WORD_CHARS}); send one word per entry, not phrases or other text.", index=index)
        if not (math.isfinite(item.start) and math.isfinite(item.end)):
            raise InvalidTranscript(f"{_describe(item)} has a time that is not a finite number; give times in seconds.", index=index)
        if item.start < 0 or item.end < 0:
            raise InvalidTranscript(f"{_describe(item)} has a negative time; times are seconds from the start of the audio.", index=index)
        if item.end < item.start:
            raise InvalidTranscript(
                f"{_describe(item)} ends before it starts; swap the times or fix the end (end must be >= start).", index=index
            )
        if duration is not None and item.start >= duration:
            hint = ("the times look like milliseconds: give them in seconds (divide by 1000)" if _in_milliseconds(raw, duration)
                    else "remove it or send the audio it belongs to")
            raise InvalidTranscript(
                f"{_describe(item)} starts at or after the end of the audio ({duration:.3f} s); {hint}.",
                index=index,
            )
        if duration is not None and item.end > duration + END_OVERRUN_TOLERANCE:
            raise InvalidTranscript(
                f"{_describe(item)} ends {item.end - duration:.3f} s after the audio ({duration:.3f} s), more than the "
                f"{END_OVERRUN_TOLERANCE} s tolerated; check that the transcript belongs to this audio.",
                index=index,
            )
    # Sorted by (start, end); a stable sort keeps the file's order for identical times. Indices stay the original ones for messages.
    order = sorted(range(len(raw)), key=lambda i: (raw[i].start, raw[i].end))
    for previous, current in zip(order, order[1:]):
        a, b = raw[previous], raw[current]
        if b.start < a.end - OVERLAP_TOLERANCE:
            raise InvalidTranscript(
                f"{_describe(b)} overlaps {_describe(a)} by {a.end - b.start:.3f} s "
                f"(more than {OVERLAP_TOLERANCE} s); make each word start at or after the end of the one before.",
                index=current,
            )
    end_limit = math.inf if duration is None else duration
    return tuple(Word(raw[i].word, raw[i].start, min(raw[i].end, end_limit)) for i in order)
