"""Readers of the JSON that hosted speech-to-text services return: AWS Transcribe, Rev.ai, Deepgram, AssemblyAI,
Azure Speech.

Each keeps only words with their own times; punctuation and words the service did not time are noted and
skipped, so a user sees what was left out. Shapes follow each service's documented response.
"""

from __future__ import annotations

from typing import Any

from app.errors import InvalidTranscript
from app.speech.transcripts import RawWord
from app.speech.transcripts import seconds as _number

Read = tuple[str, list[RawWord], list[str]]


def _list(value: object, what: str) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise InvalidTranscript(f"{what} must be a list of objects as the service writes it; send the file unchanged.")
    return value


def is_aws(document: dict[str, Any]) -> bool:
    results = document.get("results")
    return isinstance(results, dict) and "items" in results


def read_aws(document: dict[str, Any]) -> Read:
    """AWS Transcribe: results.items[], "pronunciation" items carry start_time/end_time strings."""
    words: list[RawWord] = []
    notes: list[str] = []
    for i, item in enumerate(_list(document["results"]["items"], '"results.items"')):
        alternatives = _list(item.get("alternatives") or [{}], f'"alternatives" of item {i}')
        content = str(alternatives[0].get("content", "")).strip() if isinstance(alternatives[0], dict) else ""
        if item.get("type") == "punctuation" or not content:
            continue  # punctuation has no time of its own
        if "start_time" not in item or "end_time" not in item:
            notes.append(f'"{content}" (item {i}) has no times and was skipped')
            continue
        where = f"item {i}"
        words.append(RawWord(content, _number(item["start_time"], f"start_time of {where}"),
                             _number(item["end_time"], f"end_time of {where}"), where))
    return "aws-transcribe-json", words, notes


def is_revai(document: dict[str, Any]) -> bool:
    return isinstance(document.get("monologues"), list)


def read_revai(document: dict[str, Any]) -> Read:
    """Rev.ai: monologues[].elements[], "text" elements with ts / end_ts in seconds."""
    words: list[RawWord] = []
    notes: list[str] = []
    for m, monologue in enumerate(_list(document["monologues"], '"monologues"')):
        for e, element in enumerate(_list(monologue.get("elements", []), f'"elements" of monologue {m}')):
            value = str(element.get("value", "")).strip()
            if element.get("type") != "text" or not value:
                continue  # "punct" elements: spaces and punctuation
            where = f"monologue {m} element {e}"
            if "ts" not in element or "end_ts" not in element:
                notes.append(f'"{value}" ({where}) has no times and was skipped')
                continue
            words.append(RawWord(value, _number(element["ts"], f"ts of {where}"),
                                 _number(element["end_ts"], f"end_ts of {where}"), where))
    return "revai-json", words, notes


def is_deepgram(document: dict[str, Any]) -> bool:
    results = document.get("results")
    return isinstance(results, dict) and isinstance(results.get("channels"), list)


def read_deepgram(document: dict[str, Any]) -> Read:
    """Deepgram: results.channels[0].alternatives[0].words[] (start, end in seconds; punctuated_word if asked)."""
    channels = _list(document["results"]["channels"], '"results.channels"')
    notes = [f"{len(channels)} channels found: words were read from channel 0"] if len(channels) > 1 else []
    alternatives = _list(channels[0].get("alternatives", []), '"alternatives" of channel 0') if channels else []
    words: list[RawWord] = []
    for w, item in enumerate(_list(alternatives[0].get("words", []), '"words"') if alternatives else []):
        text = str(item.get("punctuated_word", item.get("word", ""))).strip()
        where = f"word {w}"
        if not text:
            continue
        words.append(RawWord(text, _number(item.get("start"), f"start of {where}"), _number(item.get("end"), f"end of {where}"), where))
    return "deepgram-json", words, notes


def is_assemblyai(document: dict[str, Any]) -> bool:
    """AssemblyAI words have "text" (Whisper's have "word") and integer millisecond times."""
    words = document.get("words")
    return (isinstance(words, list) and bool(words) and all(isinstance(w, dict) for w in words)
            and all("text" in w and "word" not in w for w in words))


def read_assemblyai(document: dict[str, Any]) -> Read:
    """AssemblyAI: words[] with text, start and end in milliseconds."""
    words: list[RawWord] = []
    for w, item in enumerate(_list(document["words"], '"words"')):
        text = str(item.get("text", "")).strip()
        where = f"word {w}"
        if text:
            words.append(RawWord(text, _number(item.get("start"), f"start of {where}", 1e-3),
                                 _number(item.get("end"), f"end of {where}", 1e-3), where))
    return "assemblyai-json", words, []


TICK = 1e-7  # Azure times are in ticks of 100 ns


def is_azure(document: dict[str, Any]) -> bool:
    """Batch transcription (recognizedPhrases[]) or one Speech SDK result with the detailed format (NBest[])."""
    return isinstance(document.get("recognizedPhrases"), list) or isinstance(document.get("NBest"), list)


def read_azure(document: dict[str, Any]) -> Read:
    """Azure Speech: the best of each phrase's nBest/NBest, its words with offset and duration in ticks.

    Batch transcription writes recognizedPhrases[].nBest[].words[] (word, offsetInTicks, durationInTicks); the
    SDK's detailed result (or a list of them, one per utterance) NBest[].Words[] (Word, Offset, Duration). A
    stereo recording has phrases per channel: the channel with the most words is read, and the note says so.
    """
    by_channel: dict[str, tuple[list[RawWord], list[str]]] = {}
    for p, phrase in enumerate(_list(document.get("recognizedPhrases", [document]), '"recognizedPhrases"')):
        words, notes = by_channel.setdefault(str(phrase.get("channel", 0)), ([], []))
        best = _list(phrase.get("nBest", phrase.get("NBest", [])), f'"nBest" of phrase {p}')
        if not best:
            continue
        items = _list(best[0].get("words", best[0].get("Words", [])), f'"words" of phrase {p}')
        if not items and (best[0].get("lexical") or best[0].get("Lexical")):
            raise InvalidTranscript("The Azure Speech result has no word times; ask for them (batch: "
                                    '"wordLevelTimestampsEnabled": true; SDK: request_word_level_timestamps()).')
        for w, item in enumerate(items):
            text = str(item.get("word", item.get("Word", ""))).strip()
            where = f"phrase {p} word {w}"
            offset = item.get("offsetInTicks", item.get("Offset"))
            duration = item.get("durationInTicks", item.get("Duration"))
            if not text:
                continue
            if offset is None or duration is None:
                notes.append(f'"{text}" ({where}) has no times and was skipped')
                continue
            start = _number(offset, f"offset of {where}", TICK)
            words.append(RawWord(text, start, start + _number(duration, f"duration of {where}", TICK), where))
    if not by_channel:
        return "azure-speech-json", [], []
    channel = max(by_channel, key=lambda c: len(by_channel[c][0]))  # the first of equals: dicts keep order
    words, notes = by_channel[channel]
    if len(by_channel) > 1:
        notes = [f"{len(by_channel)} channels found: words were read from channel {channel[:20]}, the one with "
                 "the most words", *notes]
    return "azure-speech-json", words, notes
