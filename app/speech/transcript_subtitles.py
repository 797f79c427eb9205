"""SRT and WebVTT subtitles: accepted only when every cue is one word, since cues time phrases, not words.

Spreading a phrase evenly over its cue would put each word's vector at a guessed time and the gestures
would land off the beat, silently. Word-level subtitles (``whisper --word_timestamps True
--max_words_per_line 1``) are exact, so those are read; phrase-level ones are refused with the tools that
give word times.
"""

from __future__ import annotations

import html
import re

from app.errors import InvalidTranscript
from app.speech.timed_words import RawWord, Read, is_phrase

_TIME = r"(?:(\d+):)?(\d{1,2}):(\d{2})[,.](\d{1,3})"
_CUE = re.compile(rf"^\s*{_TIME}\s*-->\s*{_TIME}")
# <i>, <c.colour>, <00:00:01.000>, {\an8}. A tag stops at the next "<" or "{": a line of many "<" and no ">" is
# then scanned in linear time, not once per "<".
_TAG = re.compile(r"<[^<>]*>|\{\\[^{}]*\}")
MAX_HOUR_DIGITS = 3  # a cue at hour 999 is far past any recording; more digits are a broken or hostile file


# Cues that describe sound rather than speech: "♪ ♪", "[Music]", "(applause)".
_SOUND = re.compile(r"[♪♫♩♬#\s]+|\[[^\[\]]*\]|\([^()]*\)")
# WhisperX writes a diarised cue as "[SPEAKER_00]: word"; the label is not a word.
_SPEAKER = re.compile(r"\[[^\[\]]{1,40}\]:\s*")


# WebVTT's character references ("&amp;", "&lt;", "&nbsp;", "&#8217;"), each ending in ";" as the format requires.
_REFERENCE = re.compile(r"&(?:[A-Za-z]{2,8}|#\d{1,7}|#[xX][0-9A-Fa-f]{1,6});")


def _plain(cue: str) -> str:
    """A cue's text without tags, its character references decoded (SRT has none, and "&" is text there)."""
    return " ".join(_REFERENCE.sub(lambda m: html.unescape(m.group()), _TAG.sub(" ", cue)).split())


def is_subtitles(text: str) -> bool:
    """WEBVTT header, or an SRT-style "00:00:01,000 --> 00:00:02,000" line among the first lines."""
    if text.lstrip().startswith("WEBVTT"):
        return True
    return any(_CUE.match(line) for line in text.splitlines()[:5])


def _cue_seconds(groups: tuple[str | None, ...]) -> float:
    hours, minutes, seconds, fraction = groups
    hours = hours.lstrip("0") or "0" if hours else hours  # 5000 leading zeros: int() refuses over 4300 digits
    if hours and len(hours) > MAX_HOUR_DIGITS:
        raise InvalidTranscript(f"A cue time has the hour {hours[:12]}{'…' if len(hours) > 12 else ''}, far past any "
                                "recording; write cue times as HH:MM:SS,mmm.")
    if int(seconds or 0) > 59 or (hours and int(minutes or 0) > 59):
        raise InvalidTranscript(f"A cue time reads {':'.join(g for g in groups[:3] if g)}: minutes and seconds run "
                                "to 59; write cue times as HH:MM:SS,mmm.")
    return int(hours or 0) * 3600 + int(minutes or 0) * 60 + int(seconds or 0) + int((fraction or "0").ljust(3, "0")) / 1000


def read_subtitles(text: str) -> Read:
    """Cues of one word each → words; a cue with several words → an error that says how to get word times.

    Two layouts that time each word inside longer cues are read too. Whisper's ``--highlight_words``: one cue per
    word with the word underlined in its line; the cues it adds for the gaps between words repeat the line
    without an underline and are skipped. YouTube's karaoke captions: ``word<00:00:01.700><c> word</c>`` lines,
    each word starting at its inline time and ending where the next begins; the plain lines that repeat the
    line before are skipped. The notes say how many cues were skipped.
    """
    kind = "webvtt" if text.lstrip().startswith("WEBVTT") else "srt"
    label = "WebVTT" if kind == "webvtt" else "SRT"
    lines = text.splitlines()
    # Karaoke captions time most of their cues inside: a stray inline time (in a NOTE, say) makes no karaoke file.
    karaoke = len(_INLINE_TIME.findall(text)) * 4 >= max(1, text.count("-->"))
    # Whisper underlines a word in most cues; an underline here and there is emphasis, not word times.
    highlight = not karaoke and text.count("<u>") * 2 > text.count("-->") > 0
    words: list[RawWord] = []
    repeats = sounds = blanks = 0
    last_shown = ""  # the last line of the last karaoke cue with text
    for number, line in enumerate(lines, start=1):
        match = _CUE.match(line)
        if not match:
            continue
        groups = match.groups()
        start, end = _cue_seconds(groups[:4]), _cue_seconds(groups[4:])
        body: list[str] = []
        for index in range(number, len(lines)):  # by index: slicing the rest per cue made a file of n cues O(n²)
            following = lines[index]
            # A cue ends at a blank line; YouTube's karaoke cues hold lines of one space, which do not end them.
            blank = not following if karaoke else not following.strip()
            # Some writers leave out the blank line between cues: the next cue's number, then its times.
            numbered = following.strip().isdigit() and index + 1 < len(lines) and _CUE.match(lines[index + 1])
            if blank or _CUE.match(following) or numbered:
                break
            body.append(following)
        if karaoke:
            # YouTube shows the line said before, then the new one: the first line of a cue that repeats the
            # last line shown is no new speech. A new line of one word has no inline time: it is said from the
            # cue's start to its end. ">>" marks a change of speaker.
            lines_ = [part.replace("&gt;&gt;", "").lstrip(" >") for part in body]
            new = lines_[1:] if lines_ and _plain(lines_[0]) == last_shown else lines_
            timed = [part for part in new if _INLINE_TIME.search(part)]
            single = [plain for part in new if not _INLINE_TIME.search(part) and (plain := _plain(part))]
            if timed:
                words += _karaoke_words(" ".join(timed), start, end, number)
            for plain in single:
                if _SOUND.fullmatch(plain):
                    sounds += 1
                elif is_phrase(plain):
                    repeats += 1  # a line without word times
                else:
                    words.append(RawWord(plain, start, end, f"cue at line {number}"))
            if not (timed or single) and _plain(" ".join(body)):
                repeats += 1
            last_shown = next((plain for part in reversed(lines_) if (plain := _plain(part))), last_shown)
            continue
        raw = " ".join(body)
        underlined = _UNDERLINED.search(raw) if highlight else None
        cue_text = _plain(underlined.group(1) if underlined else raw)
        cue_text = cue_text[2:] if cue_text.startswith("- ") else cue_text  # a speaker-change dash, not a word
        speaker = _SPEAKER.match(cue_text)
        cue_text = cue_text[speaker.end():] if speaker else cue_text
        if not cue_text:
            blanks += 1
            continue
        if _SOUND.fullmatch(cue_text):
            sounds += 1
            continue
        if is_phrase(cue_text):
            if highlight and not underlined:
                repeats += 1  # a gap between two highlighted words: the line again, nothing underlined
                continue
            raise InvalidTranscript(
                f"The {label} subtitles time whole phrases (line {number}: \"{cue_text[:40]}\"), not single words, "
                "so the words' times are unknown. Send word times instead: a Montreal Forced Aligner TextGrid, "
                "WhisperX or Whisper JSON with word_timestamps, or subtitles with one word per cue "
                "(whisper --word_timestamps True --max_words_per_line 1)."
            )
        words.append(RawWord(cue_text, start, end, f"cue at line {number}"))
    notes = []
    if karaoke:
        notes.append("karaoke captions: each word ends where the next begins")
    if repeats:
        notes.append(f"{repeats} cues without word times (repeats of a line shown before) were skipped")
    if sounds:
        notes.append(f"{sounds} cues describing sound, not speech (♪, [Music], (applause)), were skipped")
    if blanks:
        notes.append(f"{blanks} cues without text were skipped")
    return kind, words, notes


_UNDERLINED = re.compile(r"<u>((?:(?!</?u>).)*)</u>")  # stops at the next <u>: linear on a line of many <u>
_INLINE_TIME = re.compile(rf"<{_TIME}>")


def _karaoke_words(raw: str, start: float, end: float, number: int) -> list[RawWord]:
    """``first<t1><c> second</c><t2><c> third</c>``: each piece's word from its time to the next one's."""
    times, pieces, at = [start], [], 0
    for match in _INLINE_TIME.finditer(raw):
        pieces.append(raw[at : match.start()])
        times.append(_cue_seconds(match.groups()))
        at = match.end()
    pieces.append(raw[at:])
    times.append(end)
    words = []
    times = [min(max(t, start), end) for t in times]  # an inline time outside its cue is a slip, not a long word
    for k, piece in enumerate(pieces):
        word = _plain(piece)
        if word:
            words.append(RawWord(word, times[k], max(times[k], times[k + 1]), f"cue at line {number} word {k + 1}"))
    return words
