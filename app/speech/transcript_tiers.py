"""Aligners' tiers: Praat TextGrids (long, short and chronological text formats) and Montreal Forced Aligner
JSON. Both hold tiers of intervals; the word tier is found by its name, and a tier of phrases is never read as
words (their words' own times are unknown)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

from app.errors import InvalidTranscript
from app.speech.timed_words import DECIMAL, RawWord, Read, holds_phrases, is_phrase, is_silence, seconds, word_text


def read_mfa_json(tiers: dict[str, Any]) -> Read:
    """Montreal Forced Aligner JSON (``--output_format json``): tiers.{words, phones}.entries[[start, end, label]]."""
    named = [(name, tier) for name, tier in tiers.items() if isinstance(tier, dict)]
    name, tier = word_tier(named, _mfa_words)
    label_of = shown(name)
    entries = tier.get("entries")
    if not isinstance(entries, list) or not all(isinstance(e, list) and len(e) >= 3 for e in entries):
        raise InvalidTranscript(f'Tier "{label_of}" of the aligner JSON must hold entries [start, end, "word"]; '
                                "send the file as the aligner wrote it.")
    notes = _ignored([n for n, _ in named if n != name], name)
    words = []
    for i, (start, end, label, *_) in enumerate(entries):
        label = word_text(label, f'entry {i} of tier "{label_of}"')
        if not is_silence(label):
            where = f'tier "{label_of}" entry {i}'
            words.append(RawWord(label, seconds(start, f"start of {where}"), seconds(end, f"end of {where}"), where))
    return "mfa-json", words, notes


def _mfa_words(tier: dict[str, Any]) -> int:
    """Labelled entries of an MFA JSON tier that are not silence (only to choose between word tiers)."""
    entries = tier.get("entries")
    return sum(isinstance(e, list) and len(e) >= 3 and isinstance(e[2], str) and not is_silence(e[2])
               for e in entries) if isinstance(entries, list) else 0


# A tier's name is repeated in each word's place and in the notes: a name of thousands of characters on
# thousands of intervals would take gigabytes. Real names are a few words; the tier is chosen by its whole name.
MAX_TIER_NAME = 40


def shown(name: str) -> str:
    """A tier's name as messages show it: its start and its end ("... - words") when it is long."""
    return name if len(name) <= MAX_TIER_NAME else name[: MAX_TIER_NAME // 2] + "…" + name[-(MAX_TIER_NAME // 2 - 1):]
MAX_NAMED = 3  # ignored tiers named in the note; the rest are counted


def _ignored(names: list[str], read: str) -> list[str]:
    """One note for the tiers not read, naming the first few."""
    if not names:
        return []
    listed = ", ".join(f'"{shown(n)}"' for n in names[:MAX_NAMED])
    listed += f" and {len(names) - MAX_NAMED} more" if len(names) > MAX_NAMED else ""
    return [f'tier{"s" if len(names) > 1 else ""} {listed} {"were" if len(names) > 1 else "was"} ignored; '
            f'words were read from tier "{shown(read)}"']


def is_phone_tier(name: str) -> bool:
    """A tier named for phones or segments, never read as words."""
    return "phon" in name.lower() or "segment" in name.lower()


def word_tier(tiers: list[tuple[str, Any]], words_in: Callable[[Any], int]) -> tuple[str, Any]:
    """The tier that holds words: named so (words, word, ortho, ...), else the first not named for phones.

    Among tiers that fit equally (Montreal Forced Aligner writes "<speaker> - words" for each speaker), the
    one with the most words (``words_in``), as for a recognizer's channels; the first of equals.
    """
    if not tiers:
        raise InvalidTranscript("The transcript has no tier; it needs a word tier such as Montreal Forced Aligner's "
                                '"words".')
    lowered = [name.strip().lower() for name, _ in tiers]
    # In order of trust: named for words; an orthographic tier (which may hold phrases, so only when no tier
    # is named for words); any tier not named for phones.
    word_names = ("words", "word", "wrd", "mot", "mots", "wort", "wörter", "woerter", "palabras", "parole", "tokens")
    for fits in (lambda n: n.endswith(word_names), lambda n: n.startswith(("ortho", "ort", "transcri")),
                 lambda n: not is_phone_tier(n)):
        fitting = [tiers[index] for index, name in enumerate(lowered) if fits(name)]
        if fitting:
            return max(fitting, key=lambda tier: words_in(tier[1]))  # max keeps the first of equals
    return tiers[0]


def is_textgrid(text: str) -> bool:
    head = text[:200]
    # Praat's short format once began "ooTextFile short" (File type = "ooTextFile short" / "TextGrid").
    return 'Object class = "TextGrid"' in head or _CHRONOLOGICAL in head or (
        ('"ooTextFile"' in head or '"ooTextFile short"' in head) and '"TextGrid"' in head)


_CHRONOLOGICAL = '"Praat chronological TextGrid text file"'
# Long and short TextGrids hold the same sequence of values; labels ("xmin =") and indices ("[3]") are noise.
# Every alternative matches a given text one way only, so hostile input cannot make the scan quadratic.
# Outside a string, "!" starts a comment to the end of the line (the chronological format writes them).
_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<exists>|<absent>)|\[\s*(?:\d+\s*)?\]|!.*|(' + DECIMAL.pattern + ")")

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
    name, intervals = word_tier(tiers, lambda intervals: sum(not is_silence(label) for _, _, label in intervals))
    if holds_phrases(label for _, _, label in intervals):  # an utterance or sentence tier: its words' own times are unknown
        single = [(n, i) for n, i in tiers if not holds_phrases(label for _, _, label in i) and not is_phone_tier(n) and
                  any(not is_silence(label) for _, _, label in i)]
        if not single:
            example = next(label.strip() for _, _, label in intervals if is_phrase(label))
            raise InvalidTranscript(
                f'Tier "{shown(name)}" of the TextGrid times whole phrases ("{example[:40]}"), not single words, so the words\' '
                "times are unknown. Align the audio for a word tier (Montreal Forced Aligner, WebMAUS, Gentle).")
        name, intervals = single[0]
    notes = _ignored([n for n, _ in tiers if n != name], name)
    label_of = shown(name)
    if "phon" in name.lower():
        notes.append(f'no tier is named for words; tier "{label_of}" was read as words')
    words = [
        RawWord(label.strip(), xmin, xmax, f'tier "{label_of}" interval {i + 1}')
        for i, (xmin, xmax, label) in enumerate(intervals)
        if not is_silence(label) and math.isfinite(xmin)
    ]
    unreadable = sum(not math.isfinite(xmin) and not is_silence(label)
                     for xmin, _, label in intervals)
    if unreadable:
        notes.append(f"{unreadable} intervals of tier \"{label_of}\" start at a time too large to read and were skipped")
    elif not words:
        notes.append(f'tier "{label_of}" holds no word, so the motion follows the audio alone')
    return "textgrid", words, notes
