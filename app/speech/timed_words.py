"""What every transcript reader shares: the raw timed word, the one door for times, and the checks of a label.

The readers (:mod:`~app.speech.transcript_formats` and its siblings) stand on this module alone;
:mod:`app.speech.transcripts` detects the format, calls a reader and validates what it returns.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Iterable
from dataclasses import dataclass, replace

from app.errors import InvalidTranscript, shortened

@dataclass(frozen=True)
class RawWord:
    """A word as a format reader found it, before validation; ``where`` locates it for error messages."""

    word: str
    start: float
    end: float
    where: str


# What every reader returns: (format name, words, notes on what was skipped and why).
Read = tuple[str, list[RawWord], list[str]]

SUPPORTED = (
    'the service JSON [{"word", "start", "end"}], Google ASR / GENEA 2020 JSON (alternatives[].words[]), '
    "GENEA 2022/23 TSV (start<TAB>end<TAB>word), Gentle JSON, Whisper / WhisperX / faster-whisper JSON, AWS "
    "Transcribe, Azure Speech, Rev.ai, Deepgram, AssemblyAI, ElevenLabs, Speechmatics, IBM Watson, Vosk or "
    "whisper.cpp JSON, the chunks of a transformers speech-recognition pipeline (return_timestamps=\"word\"), an "
    "aeneas sync map, a Praat TextGrid (text format) or Montreal Forced Aligner JSON or CSV, a CTM file (Kaldi, "
    "NeMo), or SRT/WebVTT with one word per cue"
)
# Silence and the aligners' and recognisers' tokens for unknown speech or noise: none is a word the text encoder
# could read (MFA's "spn", Kaldi's "<unk>", "[noise]").
SILENCE_LABELS = frozenset({"", "sil", "sp", "<sil>", "<eps>", "<p:>", "#", "spn", "<unk>", "<spn>", "[unk]",
                             "<noise>", "[noise]", "[laughter]", "<v-noise>",
                             # Kaldi and CMU Sphinx recipes' sentence marks and noise words, Switchboard's tags
                             "<s>", "</s>", "!sil", "!sil!", "{ns}", "++noise++", "++laugh++", "[laugh]", "[music]",
                             "[vocalized-noise]", "<music>", "<laugh>"})
# A plain decimal time: no underscores, hex, "inf" or "nan", which float() would also take. Each digit can be
# matched one way only (no "\d+\.?\d*"), so a long run of digits costs linear time, not quadratic.
DECIMAL = re.compile(r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?")


def word_text(value: object, what: str) -> str:
    """A word's text as a reader found it, stripped (Whisper writes " word" with its leading space)."""
    if not isinstance(value, str):
        raise InvalidTranscript(f"{what} is {value!r}; the word must be a string.")
    return value.strip()


# Chinese and Japanese write no spaces between words. Their words take one to four Chinese characters or
# hiragana; katakana loanwords run longer (コミュニケーション is nine) and are not counted. A label of more than
# eight of the others holds several words.
_UNSPACED = re.compile(r"[\u3040-\u309f\u3400-\u4dbf\u4e00-\u9fff\uf900-\ufaff]")
MAX_UNSPACED_WORD = 8


def is_phrase(label: str) -> bool:
    """Several words under one time span: spaces between them, or more Chinese characters and hiragana than a
    word holds."""
    return len(label.split()) > 1 or len(_UNSPACED.findall(label)) > MAX_UNSPACED_WORD


def holds_phrases(labels: Iterable[str]) -> bool:
    """Most labels that are not silence hold several words (a word tier may have the odd "New York")."""
    spoken = [label for label in labels if not is_silence(label)]
    return bool(spoken) and sum(is_phrase(label) for label in spoken) * 2 > len(spoken)


def is_silence(label: str) -> bool:
    """An aligner's or recogniser's label for silence, noise or unknown speech, not a word."""
    return label.strip().lower() in SILENCE_LABELS


def is_invisible(label: str) -> bool:
    """No letter, digit, symbol or punctuation: only zero-width or direction marks, a byte-order mark or a lone
    combining accent. Such a label reaches the text encoder as nothing, so it is no word."""
    return not any(unicodedata.category(c)[0] in "LNSP" for c in label)


def without_controls(label: str) -> str:
    """The label without control characters (NUL, ESC sequences' ESC, DEL): never part of a word, and not to be
    echoed back into a terminal or a log. Whitespace controls stay (they separate the words of a phrase)."""
    if label.isprintable():
        return label
    return "".join(c for c in label if c.isspace() or unicodedata.category(c) != "Cc")


def spoken_words(raw: Iterable[RawWord]) -> tuple[list[RawWord], list[str]]:
    """The words of a reader's labels, whatever the format: control characters removed, silence and noise labels
    ("<s>", "!SIL", "[noise]") and invisible ones skipped, with a note for each kind skipped."""
    words: list[RawWord] = []
    silent: list[str] = []
    invisible = 0
    for word in raw:
        text = without_controls(word.word)
        if is_silence(text) and (text.strip() or not word.word.strip()):  # a label of controls alone is invisible
            silent.append(text)
        elif is_invisible(text):
            invisible += 1
        else:
            words.append(word if text == word.word else replace(word, word=text))
    notes = []
    if silent:
        labels = sorted(set(silent))[:3]
        notes.append(f"{len(silent)} silence or noise labels ({', '.join(map(repr, labels))}) were skipped")
    if invisible:
        notes.append(f"{invisible} labels without a visible character (zero-width or direction marks, a lone accent) "
                     "were skipped")
    return words, notes


# Aligners round to 10 ms; a touch of overlap at that scale is noise, not a wrong transcript.
OVERLAP_TOLERANCE = 0.01
MAX_SECONDS = 1e7  # about 116 days: any time past it is a mistake, not a recording
# Longer than any word of any language (German compounds run to about 60): a label past it is a sentence or
# other text, and a run of symbols there would make a token of each for the text encoder.
MAX_WORD_CHARS = 100


def seconds(value: object, what: str, per_second: float = 1.0) -> float:
    """A client's time as finite seconds: the one door every transcript number comes in by.

    Takes a number, a numeric string ("0.4", "0.400s") or a protobuf Duration ({"seconds", "nanos"}),
    in units of which ``per_second`` make a second (1000 for milliseconds; divided, not multiplied by 1e-3,
    so 1300 ms is 1.3 s and not 1.3000000000000003). A 400-digit integer, NaN or Infinity is a 422, never an
    OverflowError.
    """
    if isinstance(value, bool):
        raise InvalidTranscript(f"{what} is {value!r}; give the time in seconds as a number.")
    try:
        if isinstance(value, dict) and ("seconds" in value or "nanos" in value):
            parts = [value.get("seconds", 0), value.get("nanos", 0)]
            if not all(isinstance(p, int | float | str) and not isinstance(p, bool) for p in parts):
                raise InvalidTranscript(f"{what} is {value!r}; seconds and nanos must be numbers.")
            number = float(parts[0]) + float(parts[1]) / 1e9
        elif isinstance(value, int | float):
            number = float(value)
        elif isinstance(value, str):
            text = value.strip()
            if "_" in text:  # float() reads "1_0" as 10: a typo must not become a time
                raise ValueError(text)
            number = float(text[:-1] if text.endswith("s") else text)
        else:
            raise InvalidTranscript(f"{what} is {value!r}; give the time in seconds as a number.")
    except ValueError as exc:
        raise InvalidTranscript(f'{what} is "{shortened(str(value))}"; give the time in seconds, e.g. 1.25 or "1.250s".') from exc
    except OverflowError as exc:  # float(10**400)
        raise InvalidTranscript(f"{what} is {shortened(str(value))}, which is not a time within a recording; "
                                "give it in seconds.") from exc
    number /= per_second
    if not math.isfinite(number) or abs(number) > MAX_SECONDS:
        raise InvalidTranscript(f"{what} is {shortened(str(value))}, which is not a time within a recording; "
                                "give it in seconds.")
    return number


def most_words(channels: dict[str, tuple[list[RawWord], list[str]]],
               kind: str = "channel") -> tuple[list[RawWord], list[str]]:
    """The words and notes of the channel (or speaker: `kind`) with the most words (the first of equals), and a
    note if there are several."""
    if not channels:
        return [], []
    channel = max(channels, key=lambda c: len(channels[c][0]))  # dicts keep order: the first of equals
    words, notes = channels[channel]
    if len(channels) > 1:
        notes = [f"{len(channels)} {kind}s found: words were read from {kind} {channel[:20]}, the one with the "
                 "most words", *notes]
    return words, notes
