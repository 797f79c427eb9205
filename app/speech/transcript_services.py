"""Readers of the JSON that hosted speech-to-text services return: AWS Transcribe, Rev.ai, Deepgram, AssemblyAI,
ElevenLabs, Azure Speech (batch, SDK and fast transcription), Speechmatics, IBM Watson and whisper.cpp.

Each keeps only words with their own times; punctuation and words the service did not time are noted and
skipped, so a user sees what was left out. Shapes follow each service's documented response.
"""

from __future__ import annotations

import math
from typing import Any

from app.errors import InvalidTranscript, shortened
from app.speech.timed_words import OVERLAP_TOLERANCE, RawWord, Read, is_phrase, most_words, seconds


def _list(value: object, what: str) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise InvalidTranscript(f"{what} must be a list of objects as the service writes it; send the file unchanged.")
    return value


def unfinished(document: dict[str, Any]) -> str | None:
    """Why a recogniser's document holds no transcript yet: a job still running or failed, or an error reply
    (what a script saves when it writes whatever the API answered); None for anything else."""
    status = document.get("status")
    if isinstance(status, str) and status.lower() in ("queued", "processing", "error") and not document.get("words"):
        if status.lower() == "error":  # AssemblyAI's transcript object
            return (f"The AssemblyAI transcript failed ({shortened(str(document.get('error', 'no reason given')), 200)}); "
                    "send the JSON of a completed transcript.")
        return f"The AssemblyAI transcript is still {status}; poll it until its status is completed, then send that JSON."
    job = document.get("TranscriptionJob")
    if isinstance(job, dict) and "TranscriptionJobStatus" in job:  # AWS GetTranscriptionJob's reply
        state = str(job["TranscriptionJobStatus"])
        why = f": {shortened(str(job.get('FailureReason')), 200)}" if state == "FAILED" else ""
        return (f"This is AWS Transcribe's job description (TranscriptionJobStatus {shortened(state)}{why}), not "
                "its transcript; once the job is COMPLETED, download the file at Transcript.TranscriptFileUri and "
                "send that.")
    if document.get("done") is False and "name" in document:  # a long-running operation (Google) not done yet
        return "The recognition has not finished (\"done\": false); poll the operation until it is done, then send its response."
    error = document.get("error")
    message = error.get("message") if isinstance(error, dict) else None
    if isinstance(message, str) and "results" not in document:  # OpenAI's, Google's error replies
        return f"The document is the recogniser's error reply ({shortened(message, 200)}), not a transcript."
    if "err_code" in document or "err_msg" in document:  # Deepgram's error reply
        return (f"The document is Deepgram's error reply ({shortened(str(document.get('err_msg', document.get('err_code'))), 200)}), "
                "not a transcript.")
    return None


def is_aws(document: dict[str, Any]) -> bool:
    results = document.get("results")
    return isinstance(results, dict) and "items" in results


def read_aws(document: dict[str, Any]) -> Read:
    """AWS Transcribe: results.items[], "pronunciation" items carry start_time/end_time strings.

    With channel identification results.items holds every channel's words interleaved (overlapping, as two
    people talk at once); the channel with the most words is read from channel_labels, and a note says so.
    """
    results = document["results"]
    labels = results.get("channel_labels")
    channels = labels.get("channels") if isinstance(labels, dict) else None
    if isinstance(channels, list) and len(channels) > 1:
        labelled = {str(c.get("channel_label", k)): c for k, c in enumerate(_list(channels, '"results.channel_labels.channels"'))}
        return "aws-transcribe-json", *most_words({label: _aws_items(c.get("items", []), f"items of {label[:20]}")
                                                   for label, c in labelled.items()})
    words, notes = _aws_items(results["items"], '"results.items"')
    return "aws-transcribe-json", words, notes


def _aws_items(items: object, what: str) -> tuple[list[RawWord], list[str]]:
    words: list[RawWord] = []
    notes: list[str] = []
    for i, item in enumerate(_list(items, what)):
        alternatives = _list(item.get("alternatives") or [{}], f'"alternatives" of item {i}')
        content = str(alternatives[0].get("content", "")).strip() if isinstance(alternatives[0], dict) else ""
        if item.get("type") == "punctuation" or not content:
            continue  # punctuation has no time of its own
        if "start_time" not in item or "end_time" not in item:
            notes.append(f'"{content}" (item {i}) has no times and was skipped')
            continue
        where = f"item {i}"
        words.append(RawWord(content, seconds(item["start_time"], f"start_time of {where}"),
                             seconds(item["end_time"], f"end_time of {where}"), where))
    return words, notes


def is_revai(document: dict[str, Any]) -> bool:
    return isinstance(document.get("monologues"), list)


def read_revai(document: dict[str, Any]) -> Read:
    """Rev.ai: monologues[].elements[], "text" elements with ts / end_ts in seconds.

    Speakers' monologues that overlap in time (two people talking at once, or one speaker a channel) cannot
    be one sequence of words: then the speaker with the most words is read, and a note says so.
    """
    words: list[RawWord] = []
    notes: list[str] = []
    speakers: dict[str, tuple[list[RawWord], list[str]]] = {}
    for m, monologue in enumerate(_list(document["monologues"], '"monologues"')):
        start = len(words)
        for e, element in enumerate(_list(monologue.get("elements", []), f'"elements" of monologue {m}')):
            value = str(element.get("value", "")).strip()
            if element.get("type") != "text" or not value:
                continue  # "punct" elements: spaces and punctuation
            where = f"monologue {m} element {e}"
            if "ts" not in element or "end_ts" not in element:
                notes.append(f'"{value}" ({where}) has no times and was skipped')
                continue
            words.append(RawWord(value, seconds(element["ts"], f"ts of {where}"),
                                 seconds(element["end_ts"], f"end_ts of {where}"), where))
        speakers.setdefault(str(monologue.get("speaker", 0)), ([], []))[0].extend(words[start:])
    if len(speakers) > 1 and _overlap(words):
        chosen, chosen_notes = most_words(speakers, kind="speaker")
        return "revai-json", chosen, [chosen_notes[0] + " (their words overlap in time)", *notes]
    return "revai-json", words, notes


def _overlap(words: list[RawWord]) -> bool:
    """Do any two words overlap by more than validation forgives, whatever their order?"""
    ordered = sorted(words, key=lambda w: w.start)
    return any(later.start < earlier.end - OVERLAP_TOLERANCE for earlier, later in zip(ordered, ordered[1:]))


def is_deepgram(document: dict[str, Any]) -> bool:
    results = document.get("results")
    return isinstance(results, dict) and (isinstance(results.get("channels"), list)
                                          or isinstance(results.get("utterances"), list))


def read_deepgram(document: dict[str, Any]) -> Read:
    """Deepgram: results.channels[].alternatives[0].words[] (start, end in seconds; punctuated_word if asked), or,
    kept alone, results.utterances[].words[] (utterances=true), each utterance with its channel.

    With multichannel each channel has its words: the one with the most is read, and a note says so.
    """
    results = document["results"]
    if not isinstance(results.get("channels"), list):
        by_channel: dict[str, list[Any]] = {}
        for u, utterance in enumerate(_list(results["utterances"], '"results.utterances"')):
            words = _list(utterance.get("words", []), f'"words" of utterance {u}')
            by_channel.setdefault(str(utterance.get("channel", 0)), []).extend(words)
        return "deepgram-json", *most_words({channel: _deepgram_words(words, index)
                                             for index, (channel, words) in enumerate(by_channel.items())})
    channels = _list(results["channels"], '"results.channels"')
    return "deepgram-json", *most_words({str(index): _deepgram_words(_best_words(channel, index), index)
                                         for index, channel in enumerate(channels)})


def _best_words(channel: dict[str, Any], index: int) -> list[Any]:
    alternatives = _list(channel.get("alternatives", []), f'"alternatives" of channel {index}')
    return _list(alternatives[0].get("words", []), '"words"') if alternatives else []


def _deepgram_words(items: list[Any], index: int) -> tuple[list[RawWord], list[str]]:
    words: list[RawWord] = []
    for w, item in enumerate(items):
        text = str(item.get("punctuated_word", item.get("word", ""))).strip()
        where = f"word {w}" if index == 0 else f"channel {index} word {w}"
        if not text:
            continue
        words.append(RawWord(text, seconds(item.get("start"), f"start of {where}"), seconds(item.get("end"), f"end of {where}"), where))
    return words, []


def _text_words(document: dict[str, Any]) -> list[dict[str, Any]] | None:
    """words[] of objects with "text" (Whisper's have "word"): AssemblyAI's and ElevenLabs' layout."""
    words = document.get("words")
    if words is None:  # AssemblyAI's /sentences and /paragraphs: the words within each
        for key in ("sentences", "paragraphs"):
            parts = document.get(key)
            if isinstance(parts, list) and parts and all(isinstance(p, dict) and isinstance(p.get("words"), list)
                                                         for p in parts):
                words = [w for p in parts for w in p["words"]]
                break
    if (isinstance(words, list) and bool(words) and all(isinstance(w, dict) for w in words)
            and all("text" in w and "word" not in w for w in words)):
        return words
    return None


def is_elevenlabs(document: dict[str, Any]) -> bool:
    """ElevenLabs Speech-to-Text: text words, each typed "word", "spacing" or "audio_event", times in seconds."""
    words = _text_words(document)
    return words is not None and all("type" in w for w in words)


def is_assemblyai(document: dict[str, Any]) -> bool:
    """AssemblyAI: text words without a type (ElevenLabs' have one), times in milliseconds."""
    if document.get("words") == []:  # nothing recognised: AssemblyAI's own keys tell its result apart
        return bool({"audio_url", "status", "acoustic_model", "audio_duration"} & set(document))
    words = _text_words(document)
    return words is not None and not all("type" in w for w in words)


def read_assemblyai(document: dict[str, Any]) -> Read:
    """AssemblyAI: words[] with text, start and end in whole milliseconds.

    The same layout with fractional times (0.2, 1.05) is another tool's, in seconds: read so, with a note.
    """
    items = _text_words(document) or []
    fractional = any(_fractional(item.get(key)) for item in items for key in ("start", "end"))
    per_second = 1.0 if fractional else 1000.0
    by_channel: dict[str, tuple[list[RawWord], list[str]]] = {}
    for w, item in enumerate(items):
        text = str(item.get("text", "")).strip()
        where = f"word {w}"
        if text:  # multichannel results interleave every channel's words, each marked with its channel
            by_channel.setdefault(str(item.get("channel", "1")), ([], []))[0].append(
                RawWord(text, seconds(item.get("start"), f"start of {where}", per_second),
                        seconds(item.get("end"), f"end of {where}", per_second), where))
    words, notes = most_words(by_channel)
    if fractional:
        return "words-json", words, ["the word times have fractions, so they were read as seconds (AssemblyAI's "
                                     "whole numbers are read as milliseconds)", *notes]
    return "assemblyai-json", words, notes


def _fractional(time: object) -> bool:
    """0.25 or "0.25": a time with a fraction (a number or a numeric string, as ``seconds`` takes both)."""
    try:
        value = float(time) if isinstance(time, int | float | str) and not isinstance(time, bool) else 0.0
    except (ValueError, OverflowError):  # "abc", or 10**400: the reader's seconds() says what is wrong
        return False
    return math.isfinite(value) and not value.is_integer()


def read_elevenlabs(document: dict[str, Any]) -> Read:
    """ElevenLabs: words[] of type "word" with start and end in seconds; spacing and audio events are not words."""
    words: list[RawWord] = []
    events = 0
    for w, item in enumerate(_list(document["words"], '"words"')):
        text = str(item.get("text", "")).strip()
        events += item.get("type") == "audio_event"
        if item.get("type") != "word" or not text:
            continue
        where = f"word {w}"
        words.append(RawWord(text, seconds(item.get("start"), f"start of {where}"),
                             seconds(item.get("end"), f"end of {where}"), where))
    return "elevenlabs-json", words, [f"{events} audio events (laughter, applause...) were skipped"] if events else []


def is_speechmatics(document: dict[str, Any]) -> bool:
    """Speechmatics json-v2: results[] of typed items with start_time / end_time and alternatives[].content."""
    results = document.get("results")
    if isinstance(results, list) and not results:  # nothing recognised: the envelope tells the format apart
        return isinstance(document.get("job"), dict) and "format" in document
    return (isinstance(results, list) and bool(results) and all(isinstance(r, dict) for r in results)
            and all("type" in r and "start_time" in r for r in results))


def read_speechmatics(document: dict[str, Any]) -> Read:
    """Speechmatics: "word" items of results[]; punctuation and entities are not words of their own.

    With channel diarization each item names its channel ("channel_1"): the one with the most words is read.
    """
    by_channel: dict[str, tuple[list[RawWord], list[str]]] = {}
    for i, item in enumerate(_list(document["results"], '"results"')):
        alternatives = _list(item.get("alternatives") or [{}], f'"alternatives" of result {i}')
        content = str(alternatives[0].get("content", "")).strip()
        if item.get("type") != "word" or not content:
            continue
        where = f"result {i}"
        by_channel.setdefault(str(item.get("channel", "1")).removeprefix("channel_"), ([], []))[0].append(
            RawWord(content, seconds(item.get("start_time"), f"start_time of {where}"),
                    seconds(item.get("end_time"), f"end_time of {where}"), where))
    return "speechmatics-json", *most_words(by_channel)


def is_watson(document: dict[str, Any]) -> bool:
    """IBM Watson Speech to Text: results[].alternatives[].timestamps, [word, start, end] triples."""
    results = document.get("results")
    return (isinstance(results, list) and bool(results)
            and any(isinstance(r, dict) and isinstance(r.get("alternatives"), list) and r["alternatives"]
                    and isinstance(r["alternatives"][0], dict) and "timestamps" in r["alternatives"][0]
                    for r in results))


def read_watson(document: dict[str, Any]) -> Read:
    """Watson: the best alternative's timestamps of each final result (interim results repeat the words)."""
    results = _list(document["results"], '"results"')
    interim = sum(r.get("final") is False for r in results)
    words: list[RawWord] = []
    for r, result in enumerate(results):
        if result.get("final") is False:
            continue
        alternatives = _list(result.get("alternatives", []), f'"alternatives" of result {r}')
        stamps = alternatives[0].get("timestamps", []) if alternatives else []
        if not isinstance(stamps, list):
            raise InvalidTranscript(f'"timestamps" of result {r} must be a list of [word, start, end]; send the file unchanged.')
        for w, stamp in enumerate(stamps):
            where = f"result {r} word {w}"
            if not (isinstance(stamp, list) and len(stamp) == 3):
                raise InvalidTranscript(f"{where} is {str(stamp)[:60]}; Watson's timestamps are [word, start, end].")
            text = str(stamp[0]).strip()
            if text and text != "%HESITATION":
                words.append(RawWord(text, seconds(stamp[1], f"start of {where}"), seconds(stamp[2], f"end of {where}"), where))
    return "watson-json", words, [f"{interim} interim results were skipped"] if interim else []


def is_azure_fast(document: dict[str, Any]) -> bool:
    """Azure's fast transcription API: phrases[] with words[] timed in milliseconds beside combinedPhrases."""
    return isinstance(document.get("phrases"), list) and "combinedPhrases" in document


def read_azure_fast(document: dict[str, Any]) -> Read:
    """Azure fast transcription: phrases[].words[] (text, offsetMilliseconds, durationMilliseconds), channel 0."""
    phrases = _list(document["phrases"], '"phrases"')
    by_channel: dict[str, tuple[list[RawWord], list[str]]] = {}
    for p, phrase in enumerate(phrases):
        words, _ = by_channel.setdefault(str(phrase.get("channel", 0)), ([], []))
        for w, item in enumerate(_list(phrase.get("words", []), f'"words" of phrase {p}')):
            text, where = str(item.get("text", "")).strip(), f"phrase {p} word {w}"
            if text:
                start = seconds(item.get("offsetMilliseconds"), f"offsetMilliseconds of {where}", 1000.0)
                length = seconds(item.get("durationMilliseconds"), f"durationMilliseconds of {where}", 1000.0)
                words.append(RawWord(text, start, round(start + length, 3), where))  # whole ms, without float noise
    words, notes = most_words(by_channel)
    if not words and any(str(p.get("text", "")).strip() for p in phrases):
        raise InvalidTranscript('The Azure fast transcription has no word times; ask for them ("wordLevelTimestampsEnabled").')
    return "azure-speech-json", words, notes


def is_whisper_cpp(document: dict[str, Any]) -> bool:
    """whisper.cpp's --output-json: transcription[] segments with offsets {from, to} in milliseconds."""
    segments = document.get("transcription")
    return isinstance(segments, list) and bool(segments) and all(isinstance(s, dict) and "offsets" in s for s in segments)


def read_whisper_cpp(document: dict[str, Any]) -> Read:
    """whisper.cpp: one word per segment (``--max-len 1``), or words built from the timed tokens of a segment
    (``--output-json-full``); segments of several words without tokens time phrases and are refused."""
    words: list[RawWord] = []
    for s, segment in enumerate(_list(document["transcription"], '"transcription"')):
        text, offsets, where = str(segment.get("text", "")).strip(), segment.get("offsets"), f"segment {s}"
        if not text:
            continue
        if is_phrase(text) and isinstance(segment.get("tokens"), list):
            words += _token_words(segment["tokens"], s)
            continue
        if is_phrase(text):
            raise InvalidTranscript(f'whisper.cpp segment {s} ("{text[:40]}") times a phrase, not a word; run whisper.cpp '
                                    "with --max-len 1 --split-on-word (-ml 1 -sow) so each segment is one word, or "
                                    "with --output-json-full (-ojf), whose tokens have times.")
        if not isinstance(offsets, dict):
            raise InvalidTranscript(f'"offsets" of {where} must be {{"from": ms, "to": ms}}; send the file unchanged.')
        words.append(RawWord(text, seconds(offsets.get("from"), f"offsets.from of {where}", 1000.0),
                             seconds(offsets.get("to"), f"offsets.to of {where}", 1000.0), where))
    return "whisper-cpp-json", words, []


def _token_words(tokens: list[Any], s: int) -> list[RawWord]:
    """Words of whisper.cpp's timed tokens: a token that begins with a space begins a word, the others
    (" gest" + "ures", "hello" + ",") continue it; special tokens ("[_BEG_]", "[_TT_150]") are no text."""
    words: list[RawWord] = []
    for t, token in enumerate(tokens):
        if not isinstance(token, dict):
            raise InvalidTranscript(f"token {t} of whisper.cpp segment {s} is not an object; send the file unchanged.")
        text, offsets, where = str(token.get("text", "")), token.get("offsets"), f"segment {s} token {t}"
        if text.startswith(("[_", "<|")) or not text.strip():
            continue
        if not isinstance(offsets, dict):
            raise InvalidTranscript(f'"offsets" of {where} must be {{"from": ms, "to": ms}}; send the file unchanged.')
        start = seconds(offsets.get("from"), f"offsets.from of {where}", 1000.0)
        end = seconds(offsets.get("to"), f"offsets.to of {where}", 1000.0)
        if words and not text[0].isspace():
            first = words[-1]
            words[-1] = RawWord(first.word + text.strip(), first.start, max(first.end, end), first.where)
        else:
            words.append(RawWord(text.strip(), start, end, where))
    return words


TICKS_PER_SECOND = 10_000_000  # Azure times are in ticks of 100 ns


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
            start = seconds(offset, f"offset of {where}", TICKS_PER_SECOND)
            length = seconds(duration, f"duration of {where}", TICKS_PER_SECOND)
            words.append(RawWord(text, start, round(start + length, 7), where))  # whole ticks, without float noise
    return "azure-speech-json", *most_words(by_channel)
