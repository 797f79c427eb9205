"""Line-per-word tables: GENEA 2022/23 TSV, Audacity label tracks, CTM (Kaldi, NeMo) and Montreal Forced
Aligner's CSV. Tables that time phrases, ids or nothing at all are refused with what to send instead."""

from __future__ import annotations

import csv
import re

from app.errors import InvalidTranscript, shortened
from app.speech.timed_words import (
    DECIMAL, SUPPORTED, RawWord, Read, holds_phrases, is_phrase, is_silence, most_words, seconds,
)

# aeneas's plain TSV names each fragment by an id ("f000001") where a word would be.
_FRAGMENT_ID = re.compile(r"f\d{6}")
_CHANNEL = re.compile(r"\d{1,3}|[A-Za-z]")  # CTM's channel: 1, A
_TIMEISH = re.compile(r"\d[.:,]\d")  # 1.25, 00:01, 1,25 anywhere: a table of some kind, not plain text

_COMMA_DECIMAL = re.compile(r"\d+,\d+")


def _is_numbered(line: str) -> bool:
    """``1 0.30 0.70 hello``: a line number, two times and a word (a numbered label list)."""
    fields = line.split("\t") if "\t" in line else line.split()
    fields = [f.strip() for f in fields]
    return (len(fields) >= 4 and fields[0].isascii() and fields[0].isdigit()
            and all(DECIMAL.fullmatch(f) for f in fields[1:3]) and not DECIMAL.fullmatch(fields[3]))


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
    if content and {"begin", "end", "label"} <= {name.strip().lower() for name in content[0].split(",")}:
        return _read_mfa_csv(content)
    if content and _is_ctm(content[0]):
        return _read_ctm(lines)
    if content and _is_numbered(content[0]):
        raise InvalidTranscript(
            f'Line 1 of the transcript ("{shortened(content[0].strip(), 60)}") numbers the word before its two times; '
            "remove that first column, so each line is start<TAB>end<TAB>word with times in seconds.")
    if content and _is_elan(content[0]):
        raise InvalidTranscript(
            "This looks like ELAN's tab-delimited export, with a tier name before the times. Export the word tier "
            "with only its begin time, end time and annotation, times in ss.msec (File > Export As > Tab-delimited "
            "Text), and send that: start<TAB>end<TAB>word.")
    if content and not any("\t" in line or _starts_with_times(line) or _TIMEISH.search(line) for line in content):
        raise InvalidTranscript(
            f'The transcript is text without times ("{shortened(content[0].strip())}"). The words\' times are needed: '
            "align the text to the audio (Montreal Forced Aligner, Gentle, WhisperX) or ask the recogniser for "
            f"word timestamps, and send the result: {SUPPORTED}.")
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
        if len(fields) < 2 or not all(DECIMAL.fullmatch(f) for f in fields[:2]):
            if (not seen_content and not any(c.isdigit() for c in line) and not _is_float(fields[0])
                    and ("\t" in line or "start" in line.lower()) and sum(bool(f) for f in fields) >= 2):
                seen_content = True  # a header such as "start\tend\tword" (not "nan\tinf\tword", nor tabs and a word)
                continue
            if not seen_content and not ("\t" in line and (any(c.isdigit() for c in fields[0]) or _is_float(fields[0]))):
                raise InvalidTranscript(f"The transcript is not in a known format; send {SUPPORTED}.")
            raise InvalidTranscript(
                f'Line {number} of the TSV transcript ("{line.strip()[:60]}") does not start with two times; '
                f"write start<TAB>end<TAB>word with times in seconds, or send one of {SUPPORTED}."
            )
        start, end = (seconds(f, f"the {which} time on line {number}") for f, which in zip(fields, ("start", "end")))
        seen_content = True
        # A tab-separated file's third column is the word; further columns (speaker, confidence) are not.
        word = (fields[2] if "\t" in line else " ".join(fields[2:])).strip() if len(fields) > 2 else ""
        rest = word.split()
        if "\t" not in line and len(rest) == 2 and DECIMAL.fullmatch(rest[1]):  # "start end word confidence"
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
    if words and all(_FRAGMENT_ID.fullmatch(w.word) for w in words):
        raise InvalidTranscript("The third column holds aeneas's fragment ids (f000001), not words; send aeneas's "
                                "JSON sync map (os_task_file_format=json), which holds each fragment's text.")
    if holds_phrases(w.word for w in words):
        example = next(w.word for w in words if is_phrase(w.word))
        raise InvalidTranscript(f'The lines of the transcript time whole phrases ("{shortened(example)}"), not single '
                                "words, so the words' times are unknown. Align the audio for word times (Montreal "
                                "Forced Aligner, WebMAUS, Gentle) and send one word a line.")
    return "genea-tsv", words, notes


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
    return (len(fields) >= 5 and bool(DECIMAL.fullmatch(fields[2])) and bool(DECIMAL.fullmatch(fields[3]))
            and bool(_CHANNEL.fullmatch(fields[1]))  # ELAN's tier, participant and times are no CTM
            and not (DECIMAL.fullmatch(fields[0]) and ("\t" in line or DECIMAL.fullmatch(fields[4]))))


def _starts_with_times(line: str) -> bool:
    """``start end ...``: the first two fields are numbers (seconds, or milliseconds the validation names)."""
    fields = line.split(None, 2)
    return len(fields) >= 2 and all(DECIMAL.fullmatch(f) or _COMMA_DECIMAL.fullmatch(f) for f in fields[:2])


def _is_elan(line: str) -> bool:
    """``tier<TAB>[participant<TAB>]begin<TAB>end<TAB>...``: a name first, then times (ELAN's export)."""
    fields = [f.strip() for f in line.split("\t")]
    return len(fields) >= 4 and not DECIMAL.fullmatch(fields[0]) and sum(bool(DECIMAL.fullmatch(f)) for f in fields[1:]) >= 2


def _read_mfa_csv(lines: list[str]) -> Read:
    """Montreal Forced Aligner's ``--output_format csv``: Begin,End,Label,Type,Speaker; the rows of type words,
    of the speaker with the most words."""
    try:
        rows = list(csv.reader(lines))
    except csv.Error as exc:  # a field over csv's 128-KiB limit, an unclosed quote running on
        raise InvalidTranscript(f"The aligner's CSV does not parse ({exc}); send the file as the aligner wrote it.") from None
    header = [name.strip().lower() for name in rows[0]]
    column = {name: header.index(name) for name in ("begin", "end", "label", "type", "speaker") if name in header}
    by_speaker: dict[str, tuple[list[RawWord], list[str]]] = {}
    for number, row in enumerate(rows[1:], start=2):
        if len(row) < len(header):
            raise InvalidTranscript(f"Line {number} of the aligner's CSV has {len(row)} fields, fewer than its header's "
                                    f"{len(header)}; send the file as the aligner wrote it.")
        if "type" in column and row[column["type"]].strip().lower() not in ("words", "word"):
            continue
        label = row[column["label"]].strip()
        if is_silence(label):
            continue
        where = f"line {number}"
        speaker = row[column["speaker"]].strip() if "speaker" in column else ""
        by_speaker.setdefault(speaker, ([], []))[0].append(RawWord(
            label, seconds(row[column["begin"]].strip(), f"the begin on {where}"),
            seconds(row[column["end"]].strip(), f"the end on {where}"), where))
    words, notes = most_words(by_speaker, "speaker")
    if holds_phrases(w.word for w in words):
        raise InvalidTranscript("The aligner's CSV times phrases, not single words; export the word tier (its rows "
                                "of type words).")
    return "mfa-csv", words, notes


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
        if len(fields) > 8:  # word, then confidence, type and speaker at most: a longer line is something else
            raise InvalidTranscript(f'Line {number} ("{line.strip()[:60]}") has {len(fields)} fields; a CTM line has '
                                    "recording, channel, start, duration, word and up to three more (confidence, "
                                    "type, speaker). Send Kaldi's word CTM (lattice-align-words, then nbest-to-ctm).")
        for value, what in ((fields[2], "start"), (fields[3], "duration")):
            if not DECIMAL.fullmatch(value):
                raise InvalidTranscript(f'The {what} on line {number} of the CTM file is "{value[:40]}"; CTM times '
                                        "are seconds written with a decimal point, e.g. 1.25.")
        source = (fields[0], fields[1])
        sources[source] = sources.get(source, 0) + 1
        if source != next(iter(sources)):
            continue
        where = f"line {number}"
        start = seconds(fields[2], f"the start on {where}")
        words.append(RawWord(fields[4], start, start + seconds(fields[3], f"the duration on {where}"), where))
    if len(words) >= 5 and all(w.word.isdigit() for w in words):  # not a few numerals someone read out
        raise InvalidTranscript("Every word of the CTM is a number: these are word ids, as Kaldi writes them before "
                                "mapping them to words; map them with `utils/int2sym.pl -f 5 words.txt` and send that.")
    first, *others = sources
    notes = [f"the CTM holds {len(sources)} recordings or channels: words were read from {' '.join(first)}; "
             + ", ".join(f"{' '.join(o)} ({sources[o]} words)" for o in others[:5]) + " were not"] if others else []
    return "ctm", words, notes
