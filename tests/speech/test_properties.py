"""Property-based tests: every transcript reader and the WAV validator, on arbitrary input, either give a
well-formed result or one of the service's own 4xx errors; never another exception (which would be a 500)."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
import soundfile as sf
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.errors import InvalidAudio, InvalidTranscript, OverLimit
from app.speech.audio import decode_wav, probe_wav
from app.speech.transcripts import parse_transcript

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
times = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-10**500, max_value=10**500),
                  st.text(max_size=12), st.booleans(), st.none(), st.lists(st.integers(), max_size=2),
                  st.fixed_dictionaries({"seconds": st.integers(min_value=-10**30, max_value=10**30)}))
words = st.one_of(st.text(max_size=12), st.none(), st.integers())


def _check(data: str | bytes, duration: float | None = 10.0) -> None:
    try:
        result = parse_transcript(data, duration=duration, max_words=500)
    except (InvalidTranscript, OverLimit) as exc:
        assert exc.detail and exc.status in (413, 422)
        return
    starts = [w.start for w in result.words]
    assert starts == sorted(starts)
    for word in result.words:
        assert math.isfinite(word.start) and math.isfinite(word.end) and 0 <= word.start <= word.end
        assert duration is None or word.end <= duration


def _entries(keys: tuple[str, str, str]) -> st.SearchStrategy[list[dict[str, Any]]]:
    word, start, end = keys
    return st.lists(st.fixed_dictionaries({word: words, start: times, end: times}), max_size=8)


@SETTINGS
@given(_entries(("word", "start", "end")))
def test_service_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps(entries, default=str))


@SETTINGS
@given(_entries(("word", "start_time", "end_time")))
def test_google_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps({"results": [{"alternatives": [{"transcript": "x", "words": entries}]}]}, default=str))


@SETTINGS
@given(st.lists(st.fixed_dictionaries({"word": words, "case": st.sampled_from(["success", "not-found-in-audio"]),
                                       "start": times, "end": times, "alignedWord": words}), max_size=8))
def test_gentle_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps({"transcript": "x", "words": entries}, default=str))


@SETTINGS
@given(_entries(("word", "start", "end")))
def test_whisper_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps({"text": "x", "segments": [{"start": 0, "end": 1, "text": "x", "words": entries}]}, default=str))


@SETTINGS
@given(st.lists(st.fixed_dictionaries({"type": st.sampled_from(["pronunciation", "punctuation"]),
                                       "start_time": times, "end_time": times,
                                       "alternatives": st.just([{"content": "a"}])}), max_size=8))
def test_aws_json_any_values(items: list[dict[str, Any]]) -> None:
    _check(json.dumps({"results": {"items": items}}, default=str))


@SETTINGS
@given(st.lists(st.fixed_dictionaries({"type": st.just("text"), "value": words, "ts": times, "end_ts": times}),
                max_size=8))
def test_revai_json_any_values(elements: list[dict[str, Any]]) -> None:
    _check(json.dumps({"monologues": [{"speaker": 0, "elements": elements}]}, default=str))


@SETTINGS
@given(_entries(("word", "start", "end")))
def test_deepgram_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps({"results": {"channels": [{"alternatives": [{"words": entries}]}]}}, default=str))


@SETTINGS
@given(_entries(("text", "start", "end")))
def test_assemblyai_json_any_values(entries: list[dict[str, Any]]) -> None:
    _check(json.dumps({"text": "x", "words": entries}, default=str))


@SETTINGS
@given(st.lists(st.tuples(st.text(alphabet="0123456789.-e,", max_size=8), st.text(alphabet="0123456789.-e", max_size=8),
                          st.text(max_size=8)), max_size=8))
def test_tsv_any_values(rows: list[tuple[str, str, str]]) -> None:
    _check("".join(f"{a}\t{b}\t{c}\n" for a, b, c in rows))


@SETTINGS
@given(st.lists(st.tuples(st.floats(-5, 20), st.floats(-5, 20), st.text(alphabet='abc "', max_size=6)), max_size=6))
def test_textgrid_any_intervals(intervals: list[tuple[float, float, str]]) -> None:
    body = "".join(f'        intervals [{i + 1}]:\n            xmin = {a}\n            xmax = {b}\n'
                   f'            text = "{t}"\n' for i, (a, b, t) in enumerate(intervals))
    _check('File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 10\ntiers? <exists>\nsize = 1\n'
           f'item []:\n    item [1]:\n        class = "IntervalTier"\n        name = "words"\n        xmin = 0\n'
           f'        xmax = 10\n        intervals: size = {len(intervals)}\n' + body)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 10**6), st.text(max_size=10)), max_size=6))
def test_subtitles_any_cues(cues: list[tuple[int, int, str]]) -> None:
    def stamp(ms: int) -> str:
        return f"{ms // 3600000:02d}:{ms // 60000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"

    _check("".join(f"{i + 1}\n{stamp(a)} --> {stamp(b)}\n{t}\n\n" for i, (a, b, t) in enumerate(cues)))


@SETTINGS
@given(st.binary(max_size=300))
def test_any_bytes_as_a_transcript(blob: bytes) -> None:
    _check(blob)


def _valid_wav() -> bytes:
    buffer = io.BytesIO()
    sf.write(buffer, (0.1 * np.sin(np.arange(4000) / 10)).astype(np.float32), 16000, subtype="PCM_16", format="WAV")
    return buffer.getvalue()


VALID = _valid_wav()


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 255)), min_size=1, max_size=12),
       st.integers(0, len(VALID)))
def test_wav_validator_on_mutated_files(edits: list[tuple[int, int]], cut: int) -> None:
    """Bytes changed anywhere (header fields included) and the file cut anywhere: decoded, or InvalidAudio."""
    blob = bytearray(VALID)
    for where, value in edits:
        blob[where] = value
    try:
        audio = decode_wav(bytes(blob[:cut] if cut > 44 else blob), max_duration=60)
    except (InvalidAudio, OverLimit) as exc:
        assert exc.detail
        return
    assert audio.samples.dtype == np.float32 and np.isfinite(audio.samples).all() and audio.duration > 0


@SETTINGS
@given(st.binary(max_size=200))
def test_wav_validator_on_any_bytes(blob: bytes) -> None:
    try:
        probe_wav(b"RIFF" + blob)
    except (InvalidAudio, OverLimit):
        pass
