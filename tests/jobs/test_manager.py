"""Accepting jobs: pairing by stem, limits, idempotency, owners; on both backends."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from app.errors import (
    Conflict,
    IdempotencyKeyReused,
    InvalidAudio,
    InvalidJob,
    InvalidTranscript,
    JobNotFound,
    OverLimit,
    ServiceBusy,
)
from app.jobs.manager import JobManager, Part, pair_parts, stem_of
from app.service import GestureOptions, GestureService
from tests.api.conftest import speech_wav, words_json
from tests.jobs.conftest import make_manager


def part(field: str, name: str, data: bytes | str = b"x") -> Part:
    return Part(field, name, io.BytesIO(data.encode() if isinstance(data, str) else data))


def test_stem_of_drops_one_suffix() -> None:
    assert [stem_of(n) for n in ("take 1.wav", "a.b.json", "plain", ".hidden")] == ["take 1", "a.b", "plain", ".hidden"]


def test_pair_parts_pairs_by_stem_and_allows_audio_alone() -> None:
    pairs = pair_parts([part("audio", "b.wav"), part("transcript", "a.TextGrid"), part("audio", "a.wav")], 10)
    assert [(name, a.filename, t.filename if t else None) for name, a, t in pairs] == [
        ("a", "a.wav", "a.TextGrid"), ("b", "b.wav", None)]


@pytest.mark.parametrize(("parts", "named"), [
    ([part("audio", "a.wav"), part("transcript", "b.json")], "'b.json'"),  # transcript without audio
    ([part("audio", "a.wav"), part("audio", "a.WAV")], "'a'"),  # two audio parts, one stem
    ([part("audio", "a.wav"), part("transcript", "a.json"), part("transcript", "a.tsv")], "'a'"),
    ([part("audio", "../../etc/passwd.wav")], "'../../etc/passwd.wav'"),
    ([part("audio", "C:\\x\\a.wav")], "'C:\\\\x\\\\a.wav'"),
    ([part("audio", ".env.wav")], "'.env.wav'"),
    ([part("audio", "")], "''"),
    ([part("audio", "a\x00b.wav")], "'a\\x00b.wav'"),
])
def test_pair_parts_refuses_naming_the_part(parts: list[Part], named: str) -> None:
    with pytest.raises(InvalidJob) as caught:
        pair_parts(parts, 10)
    assert named in caught.value.detail


def test_pair_parts_needs_audio_and_bounds_items() -> None:
    with pytest.raises(InvalidJob, match="no audio"):
        pair_parts([], 10)
    with pytest.raises(OverLimit, match="3 items; the limit is 2"):
        pair_parts([part("audio", f"{n}.wav") for n in range(3)], 2)


def _submit(manager: JobManager, names: tuple[str, ...] = ("a", "b"), seconds: float = 1.0, key: str | None = None,
            seed: int | None = 3, owner: str = ""):
    parts = [part("audio", f"{n}.wav", speech_wav(seconds, seed=i)) for i, n in enumerate(names)]
    parts.append(part("transcript", f"{names[0]}.json", words_json(3, seconds)))
    return manager.accept(owner, GestureOptions(format="json", seed=seed), parts, key)


def test_accept_stores_inputs_and_enqueues_every_item(manager: JobManager) -> None:
    job, created = _submit(manager)
    assert created and job.status == "queued" and [i.name for i in job.items] == ["a", "b"]
    assert [i.has_transcript for i in job.items] == [True, False]
    assert manager.files.audio(job.id, "a").read_bytes()[:4] == b"RIFF"
    assert manager.files.transcript(job.id, "a").is_file() and not manager.files.transcript(job.id, "b").exists()
    assert manager.queue.pending() == 2
    assert not list(manager.files.root.glob(".staging-*"))


def test_accept_picks_one_seed_per_item_when_none_is_sent(manager: JobManager) -> None:
    job, _ = _submit(manager, names=tuple("abcdef"), seed=None)
    assert len({i.seed for i in job.items}) > 1  # fixed at submission, so a re-run gives the same bytes


def test_accept_refuses_a_bad_wav_naming_the_item(manager: JobManager) -> None:
    parts = [part("audio", "good.wav", speech_wav(1.0)), part("audio", "bad.wav", b"ID3\x04 not a wav")]
    with pytest.raises(InvalidAudio, match="Item 'bad'"):
        manager.accept("", GestureOptions(), parts)
    assert manager.store.index() == [] and manager.queue.pending() == 0
    assert not list(manager.files.root.glob("*"))  # nothing left behind


def test_accept_limits_audio_seconds_and_active_jobs(backend: tuple[str | None, Path],
                                                     tiny_service: GestureService) -> None:
    manager = make_manager(*backend, tiny_service, max_audio_seconds=2.5, max_active_jobs=1, retry_after=7)
    with pytest.raises(OverLimit, match="3.0 s in all; the limit is 2.5 s"):
        _submit(manager, names=("a", "b", "c"))
    _submit(manager)
    with pytest.raises(ServiceBusy) as busy:
        _submit(manager)
    assert busy.value.extra["retry_after"] == 7


def test_accept_idempotency_key_three_cases(manager: JobManager) -> None:
    first, created = _submit(manager, key="k-1")
    again, created_again = _submit(manager, key="k-1")
    assert created and not created_again and again.id == first.id
    assert manager.queue.pending() == 2  # the replay enqueued nothing
    with pytest.raises(IdempotencyKeyReused):
        _submit(manager, key="k-1", seed=4)  # same key, another payload
    manager.store.claim_key("", "k-2", "whatever", now=__import__("time").time(), stale_after=60)
    with pytest.raises(Conflict, match="still being accepted"):
        _submit(manager, key="k-2")
    other_owner, created_other = _submit(manager, key="k-1", owner="someone-else")
    assert created_other and other_owner.id != first.id


def test_owner_isolation(manager: JobManager) -> None:
    job, _ = _submit(manager, owner="alice")
    assert manager.get("alice", job.id).id == job.id
    for call in (manager.get, manager.cancel, manager.delete):
        with pytest.raises(JobNotFound):
            call("bob", job.id)
    assert manager.page("bob", None, 10, 0) == ([], 0)
    assert manager.page("alice", "queued", 10, 0)[1] == 1


def test_cancel_and_delete(manager: JobManager) -> None:
    job, _ = _submit(manager)
    cancelled = manager.cancel("", job.id)
    assert cancelled.status == "cancelled" and {i.status for i in cancelled.items} == {"cancelled"}
    assert cancelled.finished is not None
    with pytest.raises(Conflict):
        _submit_and_finish_cancel(manager)
    manager.delete("", job.id)
    assert not manager.files.folder(job.id).exists()
    with pytest.raises(JobNotFound):
        manager.get("", job.id)


def _submit_and_finish_cancel(manager: JobManager) -> None:
    job, _ = _submit(manager, names=("z",))

    def done(doc):  # type: ignore[no-untyped-def]
        doc.items[0].status = "succeeded"

    manager.store.update(job.id, done)
    manager.cancel("", job.id)  # a finished job has nothing to cancel: 409


def test_item_names_are_file_names_without_what_breaks_urls_zips_and_headers() -> None:
    assert pair_parts([part("audio", "日本.wav")], 10)[0][0] == "日本"
    assert pair_parts([part("audio", "take 1.wav")], 10)[0][0] == "take 1"
    assert pair_parts([part("audio", "नमस्ते.wav")], 10)[0][0] == "नमस्ते"  # marks of Indic scripts
    assert pair_parts([part("audio", "สวัสดี.wav")], 10)[0][0] == "สวัสดี"
    for emoji in ("🎤", "🎤 take 2", "👩\u200d🔬", "👋🏽", "1\ufe0f\u20e3", "🇯🇵", "€ 5",  # ZWJ, skin tone, keycap, flag
                  "会議\u3000第2回", "take\u00a01"):  # the spaces an IME and a word processor type
        assert pair_parts([part("audio", f"{emoji}.wav")], 10)[0][0] == emoji
    for name in ("a\n.wav", "a\r.wav", "job.wav", "JOB.wav", "CON.wav", "aux.wav", "com1.wav",
                 "会" * 70 + ".wav", "\u0301a.wav", "a\u202eb.wav", "a\uff0fb.wav", "COM¹.wav", "ＣＯＮ.wav",
                 "\u200d🎤.wav", "🎤\u200d.wav", "\u3000a.wav", "a\u00a0.wav", "a\u200bb.wav", "a^b.wav", "a`b.wav"):  # too long in UTF-8, a lone mark
        with pytest.raises(InvalidJob):
            pair_parts([part("audio", name)], 10)


def test_item_names_that_look_the_same_are_refused_together() -> None:
    for pair in (("ab", "a\u200db"), ("ab", "a\u034fb"), ("❤", "❤\ufe0f")):
        with pytest.raises(InvalidJob, match="differ only"):
            pair_parts([part("audio", f"{name}.wav") for name in pair], 10)


def test_a_transcript_declaring_its_charset_is_stored_as_utf8(manager: JobManager) -> None:
    """The worker reads the stored file as any transcript: one in Shift_JIS is kept as the UTF-8 it means."""
    words = "0.10\t0.40\tこんにちは\n0.50\t0.90\t世界\n"
    declared = Part("transcript", "a.tsv", io.BytesIO(words.encode("shift_jis")), "text/plain; charset=Shift_JIS")
    job, _ = manager.accept("", GestureOptions(format="json", seed=1),
                            [part("audio", "a.wav", speech_wav(1.0)), declared])
    assert manager.files.transcript(job.id, "a").read_text(encoding="utf-8") == words
    wrong = Part("transcript", "a.tsv", io.BytesIO(b"\x80\x80"), "text/plain; charset=shift_jis")
    with pytest.raises(InvalidTranscript, match="Transcript 'a.tsv': The transcript is declared as 'shift_jis'"):
        manager.accept("", GestureOptions(), [part("audio", "a.wav", speech_wav(1.0)), wrong])
