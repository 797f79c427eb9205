"""Results of several channels or speakers, as recognizers and aligners write them: the words of one person are
read (the one with the most words) and a note says so, instead of a refusal that blames overlapping times."""

from __future__ import annotations

import json

from app.speech.transcripts import Transcript, parse_transcript
from tests.speech.conftest import textgrid_text

# Two people at once: the agent says 6 words, the caller 2 of them over the agent's.
AGENT = [(0.1 + 0.3 * i, 0.35 + 0.3 * i, f"agent{i}") for i in range(6)]
CALLER = [(0.2, 0.4, "caller0"), (0.8, 1.0, "caller1")]


def spans(transcript: Transcript) -> list[tuple[str, float, float]]:
    return [(w.word, round(w.start, 6), round(w.end, 6)) for w in transcript.words]


def interleaved(make) -> list[dict[str, object]]:
    """Both people's words in time order, as a multichannel result lists them."""
    tagged = [(s, e, w, "1") for s, e, w in AGENT] + [(s, e, w, "2") for s, e, w in CALLER]
    return [make(s, e, w, channel) for s, e, w, channel in sorted(tagged)]


def test_assemblyai_multichannel_reads_the_channel_with_most_words() -> None:
    words = interleaved(lambda s, e, w, c: {"text": w, "start": round(s * 1000), "end": round(e * 1000),
                                            "confidence": 0.9, "speaker": c, "channel": c})
    transcript = parse_transcript(json.dumps({"status": "completed", "multichannel": True, "words": words}), duration=2.0)
    assert transcript.format == "assemblyai-json"
    assert spans(transcript) == [(w, round(s, 6), round(e, 6)) for s, e, w in AGENT]
    assert transcript.skipped == ("2 channels found: words were read from channel 1, the one with the most words",)


def test_speechmatics_channel_diarization_reads_the_channel_with_most_words() -> None:
    results = interleaved(lambda s, e, w, c: {"type": "word", "start_time": s, "end_time": e, "channel": f"channel_{c}",
                                              "alternatives": [{"content": w, "confidence": 0.9}]})
    transcript = parse_transcript(json.dumps({"format": "2.9", "results": results}), duration=2.0)
    assert transcript.format == "speechmatics-json"
    assert spans(transcript) == [(w, round(s, 6), round(e, 6)) for s, e, w in AGENT]
    assert transcript.skipped == ("2 channels found: words were read from channel 1, the one with the most words",)


def revai(*monologues: tuple[int, list[tuple[float, float, str]]]) -> str:
    return json.dumps({"monologues": [
        {"speaker": speaker, "elements": [{"type": "text", "value": w, "ts": s, "end_ts": e} for s, e, w in words]}
        for speaker, words in monologues]})


def test_revai_speakers_who_overlap_are_read_one_speaker() -> None:
    transcript = parse_transcript(revai((0, AGENT[:3]), (1, CALLER), (0, AGENT[3:])), duration=2.0)
    assert spans(transcript) == [(w, round(s, 6), round(e, 6)) for s, e, w in AGENT]
    assert transcript.skipped == ("2 speakers found: words were read from speaker 0, the one with the most words "
                                  "(their words overlap in time)",)


def test_revai_speakers_who_take_turns_are_all_read() -> None:
    later = [(s + 2.0, e + 2.0, w) for s, e, w in CALLER]
    transcript = parse_transcript(revai((0, AGENT), (1, later)), duration=3.5)
    assert [w for w, _, _ in spans(transcript)] == [w for _, _, w in AGENT + later]
    assert transcript.skipped == ()


def test_mfa_textgrid_of_two_speakers_reads_the_speaker_with_most_words() -> None:
    def tier(words: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
        out, t = [], 0.0
        for s, e, w in words:
            out += [(t, s, "")] if s > t else []
            out.append((s, e, w))
            t = e
        return out + [(t, 2.0, "")]

    caller_turns = [(0.1, 0.3, "yes"), (1.0, 1.2, "no")]
    text = textgrid_text(("caller - words", tier(caller_turns)), ("caller - phones", tier(caller_turns)),
                         ("agent - words", tier(AGENT)), ("agent - phones", tier(AGENT)))
    transcript = parse_transcript(text, duration=2.0)
    assert [w for w, _, _ in spans(transcript)] == [w for _, _, w in AGENT]
    assert 'words were read from tier "agent - words"' in transcript.skipped[0]


def test_mfa_json_of_two_speakers_reads_the_speaker_with_most_words() -> None:
    tiers = {"caller - words": {"type": "interval", "entries": [[s, e, w] for s, e, w in CALLER]},
             "agent - words": {"type": "interval", "entries": [[s, e, w] for s, e, w in AGENT]},
             "agent - phones": {"type": "interval", "entries": "not a list"}}
    transcript = parse_transcript(json.dumps({"start": 0, "end": 2.0, "tiers": tiers}), duration=2.0)
    assert transcript.format == "mfa-json"
    assert [w for w, _, _ in spans(transcript)] == [w for _, _, w in AGENT]


def test_praatio_textgrid_json_names_each_tier_in_a_list() -> None:
    """praatio's textgrid_json: MFA JSON's tiers as a list of {class, name, xmin, xmax, entries}."""
    tiers = [{"class": "IntervalTier", "name": "phones", "xmin": 0, "xmax": 2, "entries": [[0.1, 0.2, "HH"]]},
             {"class": "IntervalTier", "name": "words", "xmin": 0, "xmax": 2, "entries": [[s, e, w] for s, e, w in AGENT]}]
    transcript = parse_transcript(json.dumps({"xmin": 0, "xmax": 2, "tiers": tiers}), duration=2.0)
    assert transcript.format == "textgrid-json"
    assert [w for w, _, _ in spans(transcript)] == [w for _, _, w in AGENT]
