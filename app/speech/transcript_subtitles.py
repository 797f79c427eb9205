"""SRT and WebVTT subtitles: accepted only when every cue is one word, since cues time phrases, not words.

Spreading a phrase evenly over its cue would put each word's vector at a guessed time and the gestures
would land off the beat, silently. Word-level subtitles (``whisper --word_timestamps True
--max_words_per_line 1``) are exact, so those are read; phrase-level ones are refused with the tools that
give word times.
"""

from __future__ import annotations

import re

from app.errors import InvalidTranscript
from app.speech.transcripts import RawWord

Read = tuple[str, list[RawWord], list[str]]

_TIME = r"(?:(\d+):)?(\d{1,2}):(\d{2})[,.](\d{1,3})"
_CUE = re.compile(rf"^\s*{_TIME}\s*-->\s*{_TIME}")
_TAG = re.compile(r"<[^>]*>|\{\\[^}]*\}")  # <i>, <c.colour>, <00:00:01.000>, {\an8}


def is_subtitles(text: str) -> bool:
    """WEBVTT header, or an SRT-style "00:00:01,000 --> 00:00:02,000" line among the first lines."""
    if text.lstrip().startswith("WEBVTT"):
        return True
    return any(_CUE.match(line) for line in text.splitlines()[:5])


def _seconds(groups: tuple[str | None, ...]) -> float:
    hours, minutes, seconds, fraction = groups
    return int(hours or 0) * 3600 + int(minutes or 0) * 60 + int(seconds or 0) + int((fraction or "0").ljust(3, "0")) / 1000


def read_subtitles(text: str) -> Read:
    """Cues of one word each → words; a cue with several words → an error that says how to get word times."""
    kind = "webvtt" if text.lstrip().startswith("WEBVTT") else "srt"
    label = "WebVTT" if kind == "webvtt" else "SRT"
    lines = text.splitlines()
    words: list[RawWord] = []
    for number, line in enumerate(lines, start=1):
        match = _CUE.match(line)
        if not match:
            continue
        groups = match.groups()
        start, end = _seconds(groups[:4]), _seconds(groups[4:])
        body: list[str] = []
        for index in range(number, len(lines)):  # by index: slicing the rest per cue made a file of n cues O(n²)
            following = lines[index]
            if not following.strip() or _CUE.match(following):
                break
            body.append(following)
        cue_text = " ".join(_TAG.sub(" ", " ".join(body)).split())
        if not cue_text:
            continue
        if len(cue_text.split()) > 1:
            raise InvalidTranscript(
                f"The {label} subtitles time whole phrases (line {number}: \"{cue_text[:40]}\"), not single words, "
                "so the words' times are unknown. Send word times instead: a Montreal Forced Aligner TextGrid, "
                "WhisperX or Whisper JSON with word_timestamps, or subtitles with one word per cue "
                "(whisper --word_timestamps True --max_words_per_line 1)."
            )
        words.append(RawWord(cue_text, start, end, f"cue at line {number}"))
    return kind, words, []
