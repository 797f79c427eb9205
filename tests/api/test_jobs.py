"""/v1/jobs through a real server: submit, poll, results byte for byte, errors, idempotency, limits, keys."""

from __future__ import annotations

import io
import logging
import shutil
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.conftest import AppFactory, Server, speech_wav, words_json, words_tsv
from tests.api.test_errors import assert_problem


def job_files(names: tuple[str, ...] = ("a", "b"), seconds: float = 1.0,
              transcripts: tuple[str, ...] = ("a",)) -> list[tuple[str, tuple[str, bytes | str, str]]]:
    files: list[tuple[str, tuple[str, bytes | str, str]]] = [
        ("audio", (f"{n}.wav", speech_wav(seconds, seed=i), "audio/wav")) for i, n in enumerate(names)]
    files += [("transcript", (f"{n}.tsv", words_tsv(3, seconds), "text/tab-separated-values")) for n in transcripts]
    return files


def wait_for(client: httpx.Client | Any, job_id: str, timeout: float = 30.0, headers: dict | None = None) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}", headers=headers or {}).json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['status']} after {timeout} s")


@pytest.mark.parametrize("fmt", ["bvh", "json", "jsonl", "sse"])
def test_jobs_results_equal_the_synchronous_endpoint(http: httpx.Client, fmt: str) -> None:
    submitted = http.post("/v1/jobs", params={"format": fmt, "seed": 11, "fps": 30}, files=job_files())
    assert submitted.status_code == 202, submitted.text
    job = submitted.json()
    assert submitted.headers["Location"] == f"/v1/jobs/{job['id']}" and int(submitted.headers["Retry-After"]) >= 1
    assert job["status"] in ("queued", "running", "succeeded") and job["options"]["format"] == fmt
    done = wait_for(http, job["id"])
    assert done["status"] == "succeeded" and done["counts"]["succeeded"] == 2
    assert done["created"] <= done["started"] <= done["finished"]
    a, b = done["items"]
    assert (a["transcript"], b["transcript"]) == (True, False) and "silence" in b["note"]
    for index, item in enumerate(done["items"]):
        result = http.get(item["result"])
        assert result.status_code == 200
        files = {"audio": ("x.wav", speech_wav(1.0, seed=index), "audio/wav")}
        if item["transcript"]:
            files["transcript"] = ("x.tsv", words_tsv(3, 1.0), "text/plain")
        sync = http.post("/v1/gestures", params={"format": fmt, "seed": 11, "fps": 30}, files=files)
        assert result.content == sync.content
        assert result.headers["content-type"] == sync.headers["content-type"]
        assert result.headers["X-Gesture-Seed"] == "11"


def test_jobs_results_zip_holds_every_result_and_the_status(http: httpx.Client) -> None:
    job = http.post("/v1/jobs", params={"format": "bvh", "seed": 1}, files=job_files()).json()
    wait_for(http, job["id"])
    archive = zipfile.ZipFile(io.BytesIO(http.get(f"/v1/jobs/{job['id']}/results.zip").content))
    assert sorted(archive.namelist()) == ["a.bvh", "b.bvh", "job.json"]
    assert archive.read("a.bvh") == http.get(f"/v1/jobs/{job['id']}/items/a").content
    assert archive.read("a.bvh").startswith(b"HIERARCHY")


def test_a_finished_jobs_zip_is_built_once_and_kept(server: Server, http: httpx.Client) -> None:
    job = http.post("/v1/jobs", params={"format": "json", "seed": 2}, files=job_files()).json()
    wait_for(http, job["id"])
    url = f"/v1/jobs/{job['id']}/results.zip"
    assert server.data_dir is not None
    before = http.head(url)  # HEAD builds nothing: the zip's length is not known yet, so it is left out
    assert before.status_code == 200 and before.content == b"" and "content-length" not in before.headers
    assert before.headers["content-type"] == "application/zip"
    assert not [p for p in server.data_dir.rglob("*results.zip*") if job["id"] in str(p)]
    first = http.get(url)
    assert first.headers["content-length"] == str(len(first.content))
    assert http.head(url).headers["content-length"] == str(len(first.content))  # kept: its length is known
    assert first.headers["content-disposition"] == f'attachment; filename="job-{job["id"]}.zip"'
    kept = [p for p in server.data_dir.rglob("results.zip") if job["id"] in str(p)]
    assert len(kept) == 1 and kept[0].read_bytes() == first.content  # kept beside the results
    assert http.get(url).content == first.content
    assert http.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert not kept[0].exists()


def test_a_results_zip_opened_survives_a_delete_and_a_delete_first_is_404(make_client: AppFactory) -> None:
    from app.api.jobs import _open_results_zip
    from app.errors import JobNotFound

    client = make_client()
    jobs = client.app.state.runtime.jobs
    ids = [client.post("/v1/jobs", params={"seed": n}, files=job_files()).json()["id"] for n in (1, 2)]
    for job_id in ids:
        wait_for(client, job_id)
    running_zip = _open_results_zip(jobs, "", ids[0])  # the handle a download streams from
    jobs.delete("", ids[0])
    with running_zip, zipfile.ZipFile(running_zip) as archive:  # still whole after the delete
        assert sorted(archive.namelist()) == ["a.bvh", "b.bvh", "job.json"]
    shutil.rmtree(jobs.files.folder(ids[1]))  # the folder gone under a build (an expiry half-way)
    with pytest.raises(JobNotFound):
        _open_results_zip(jobs, "", ids[1])


def test_jobs_list_pages_and_filters(http: httpx.Client) -> None:
    ids = [http.post("/v1/jobs", params={"seed": n}, files=job_files(("a",))).json()["id"] for n in range(3)]
    for job_id in ids:
        wait_for(http, job_id)
    page = http.get("/v1/jobs", params={"limit": 2}).json()
    assert page["limit"] == 2 and page["total"] >= 3 and len(page["jobs"]) == 2 and page["next"]
    assert [j["id"] for j in page["jobs"]] == ids[::-1][:2]  # newest first
    following = http.get(page["next"]).json()
    assert following["offset"] == 2 and following["jobs"][0]["id"] == ids[0]
    assert all(j["status"] == "succeeded" for j in http.get("/v1/jobs", params={"status": "succeeded"}).json()["jobs"])
    assert http.get("/v1/jobs", params={"status": "cancelled"}).json()["total"] == 0
    assert_problem(http.get("/v1/jobs", params={"status": "done"}), 422, "invalid-request")


def test_jobs_delete_removes_job_and_results(http: httpx.Client) -> None:
    job = http.post("/v1/jobs", files=job_files(("a",))).json()
    wait_for(http, job["id"])
    assert http.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert_problem(http.get(f"/v1/jobs/{job['id']}"), 404, "job-not-found")
    assert_problem(http.get(f"/v1/jobs/{job['id']}/items/a"), 404, "job-not-found")
    assert_problem(http.delete(f"/v1/jobs/{job['id']}"), 404, "job-not-found")


def test_jobs_cancel_a_queued_job(make_client: AppFactory) -> None:
    client = make_client(job_workers=0)  # an API-only replica: nothing runs, so the job stays queued
    job = client.post("/v1/jobs", files=job_files()).json()
    cancelled = client.post(f"/v1/jobs/{job['id']}/cancel")
    assert cancelled.status_code == 200
    assert cancelled.json()["status"] == "cancelled" and cancelled.json()["counts"]["cancelled"] == 2
    assert_problem(client.get(f"/v1/jobs/{job['id']}/items/a"), 409, "conflict")
    assert client.post(f"/v1/jobs/{job['id']}/cancel").status_code == 200  # cancelling twice is harmless


def test_jobs_cancel_a_finished_job_is_409(http: httpx.Client) -> None:
    job = http.post("/v1/jobs", files=job_files(("a",))).json()
    wait_for(http, job["id"])
    assert_problem(http.post(f"/v1/jobs/{job['id']}/cancel"), 409, "conflict")


@pytest.mark.parametrize(("files", "named"), [
    ([("audio", ("a.wav", speech_wav(1.0), "audio/wav")), ("transcript", ("b.json", words_json(2, 1), "text/plain"))],
     "'b.json' pairs with an audio file named 'b.wav'"),
    ([("audio", ("a.wav", speech_wav(1.0), "audio/wav")), ("audio", ("a.wav", speech_wav(1.0), "audio/wav"))],
     "share the name 'a'"),
    ([("audio", ("../up.wav", speech_wav(1.0), "audio/wav"))], "'../up.wav'"),
    ([("audio", ("a.wav", speech_wav(1.0), "audio/wav")), ("notes", ("n.txt", b"x", "text/plain"))], "'notes'"),
    ([("audio", ("ok.wav", speech_wav(1.0), "audio/wav")), ("audio", ("bad.wav", b"fLaC....", "audio/flac"))],
     "Item 'bad'"),
])
def test_jobs_bad_parts_are_422_naming_them(http: httpx.Client, files: list, named: str) -> None:
    response = http.post("/v1/jobs", files=files)
    assert response.status_code == 422, response.text
    assert named in response.json()["detail"]


def test_jobs_transcript_as_text_field_is_422(http: httpx.Client) -> None:
    response = http.post("/v1/jobs", files=job_files(("a",), transcripts=()), data={"transcript": "[]"})
    assert "file part" in assert_problem(response, 422, "invalid-job")["detail"]


def test_jobs_unknown_model_is_404_before_anything_is_stored(http: httpx.Client) -> None:
    assert_problem(http.post("/v1/jobs", params={"model": "nope"}, files=job_files()), 404, "model-not-found")


def test_jobs_idempotency_key_three_cases(make_client: AppFactory) -> None:
    client = make_client(job_workers=0)
    first = client.post("/v1/jobs", files=job_files(), headers={"Idempotency-Key": '"order-42"'})
    again = client.post("/v1/jobs", files=job_files(), headers={"Idempotency-Key": '"order-42"'})
    assert first.status_code == again.status_code == 202
    assert again.json()["id"] == first.json()["id"] and again.headers["Idempotent-Replayed"] == "true"
    assert client.get("/v1/jobs").json()["total"] == 1
    other = client.post("/v1/jobs", params={"fps": 60}, files=job_files(), headers={"Idempotency-Key": "order-42"})
    assert_problem(other, 422, "idempotency-key-reused")
    jobs = client.app.state.runtime.jobs  # a request still being accepted under the key holds it
    jobs.store.claim_key("", "order-43", "in-flight", now=time.time(), stale_after=60)
    assert_problem(client.post("/v1/jobs", files=job_files(), headers={"Idempotency-Key": "order-43"}),
                   409, "conflict")
    assert_problem(client.post("/v1/jobs", files=job_files(), headers={"Idempotency-Key": "bad key"}),
                   422, "invalid-job")
    twice = client.post("/v1/jobs", files=job_files(), headers=[("Idempotency-Key", "order-44"),
                                                                 ("Idempotency-Key", "order-45")])
    assert_problem(twice, 422, "invalid-job")
    assert "2 Idempotency-Key headers" in twice.json()["detail"]
    assert client.get("/v1/jobs").json()["total"] == 1  # neither key made a job


def test_jobs_limits(make_client: AppFactory) -> None:
    client = make_client(job_workers=0, max_job_items=2, max_job_audio_seconds=2.5, max_active_jobs=2,
                         retry_after_seconds=4)
    assert_problem(client.post("/v1/jobs", files=job_files(("a", "b", "c"))), 413, "over-limit")
    assert_problem(client.post("/v1/jobs", files=job_files(("a", "b"), seconds=1.5)), 413, "over-limit")
    for _ in range(2):
        assert client.post("/v1/jobs", files=job_files(("a",))).status_code == 202
    full = client.post("/v1/jobs", files=job_files(("a",)))
    assert_problem(full, 503, "busy")
    assert full.headers["Retry-After"] == "4"
    small = make_client(job_workers=0, max_job_upload_bytes=10_000)
    assert_problem(small.post("/v1/jobs", files=job_files(("a",))), 413, "over-limit")


def test_jobs_exist_only_for_the_key_that_made_them(make_client: AppFactory) -> None:
    client = make_client(api_keys=["alice-key", "bob-key"])
    alice, bob = {"Authorization": "Bearer alice-key"}, {"Authorization": "Bearer bob-key"}
    assert_problem(client.post("/v1/jobs", files=job_files()), 401, "unauthorized")
    job = client.post("/v1/jobs", files=job_files(), headers=alice).json()
    wait_for(client, job["id"], headers=alice)
    base = f"/v1/jobs/{job['id']}"
    for method, path in (("GET", base), ("GET", base + "/items/a"), ("GET", base + "/results.zip"),
                         ("POST", base + "/cancel"), ("DELETE", base)):
        assert_problem(client.request(method, path, headers=bob), 404, "job-not-found")
    assert client.get("/v1/jobs", headers=bob).json()["total"] == 0
    assert client.get("/v1/jobs", headers=alice).json()["total"] == 1
    assert client.get(base + "/items/a", headers=alice).status_code == 200


def test_jobs_appear_in_metrics(http: httpx.Client) -> None:
    job = http.post("/v1/jobs", files=job_files(("a",))).json()
    wait_for(http, job["id"])
    text = http.get("/metrics").text
    assert 'gesture_jobs{state="succeeded"}' in text and "gesture_job_queue_depth" in text
    assert 'gesture_job_items_total{status="succeeded"}' in text
    assert 'route="/v1/jobs/{job_id}"' in text  # templates, not ids, as labels


def test_jobs_item_names_with_spaces_have_working_links(http: httpx.Client) -> None:
    files = [("audio", ("take 1.wav", speech_wav(1.0), "audio/wav"))]
    job = wait_for(http, http.post("/v1/jobs", files=files).json()["id"])
    [item] = job["items"]
    assert item["name"] == "take 1" and item["result"].endswith("/items/take%201")
    result = http.get(item["result"])
    assert result.status_code == 200 and 'filename="take 1.bvh"' in result.headers["content-disposition"]


def test_jobs_transcript_parts_have_the_transcript_size_limit(make_client: AppFactory) -> None:
    client = make_client(job_workers=0, max_transcript_bytes=1000)
    files = job_files(("a",), transcripts=()) + [("transcript", ("a.tsv", "0.1\t0.2\tword\n" * 200, "text/plain"))]
    body = assert_problem(client.post("/v1/jobs", files=files), 413, "over-limit")
    assert "'a.tsv' is 2600 bytes" in body["detail"] and "GESTURE_MAX_TRANSCRIPT_BYTES" in body["detail"]
    assert client.get("/v1/jobs").json()["total"] == 0  # nothing stored


def test_jobs_too_many_parts_and_broken_multipart_say_what_to_do(make_client: AppFactory) -> None:
    client = make_client(job_workers=0, max_job_items=2)
    many = job_files(("a", "b"), transcripts=()) + [("transcript", (f"{n}.tsv", "0\t1\tw\n", "text/plain"))
                                                    for n in "cdefg"]
    body = assert_problem(client.post("/v1/jobs", files=many), 413, "over-limit")
    assert "up to 2 audio parts" in body["detail"]
    broken = client.post("/v1/jobs", content=b"--x\r\nnot a part header\r\n\r\n", headers={
        "Content-Type": "multipart/form-data; boundary=x"})
    assert "closing boundary" in assert_problem(broken, 400, "bad-request")["detail"]


def test_jobs_query_and_item_paths_are_exact(http: httpx.Client) -> None:
    body = assert_problem(http.get("/v1/jobs", params={"Limit": 5}), 422, "invalid-request")
    assert "did you mean 'limit'?" in body["errors"][0]["msg"]
    assert_problem(http.get("/v1/jobs", params=[("status", "failed"), ("status", "queued")]), 422, "invalid-request")
    job = wait_for(http, http.post("/v1/jobs", params={"format": "json"}, files=job_files(("a",))).json()["id"])
    assert http.get(f"/v1/jobs/{job['id']}/items/a").status_code == 200
    assert http.get(f"/v1/jobs/{job['id']}/items/a.json").status_code == 200  # its result's file name
    missing = assert_problem(http.get(f"/v1/jobs/{job['id']}/items/a.zip"), 404, "job-item-not-found")
    assert missing["title"] == "No such job item" and "has no item 'a.zip'; its items are: a" in missing["detail"]


def test_transcripts_query_is_exact(http: httpx.Client) -> None:
    assert_problem(http.post("/v1/transcripts", params={"durration": 2}, content=b"0\t1\tw\n"), 422, "invalid-request")
    assert_problem(http.post("/v1/transcripts", params=[("duration", 1), ("duration", 2)], content=b"0\t1\tw\n"),
                   422, "invalid-request")


def test_jobs_body_limit_and_stall_keep_their_status_while_the_form_streams(make_client: AppFactory) -> None:
    client = make_client(job_workers=0, max_job_upload_bytes=20_000)
    boundary = b"--x\r\nContent-Disposition: form-data; name=\"audio\"; filename=\"a.wav\"\r\n\r\n"

    def chunked() -> Iterator[bytes]:  # no Content-Length: the limit is found while the form is read
        yield boundary
        for _ in range(10):
            yield bytes(4000)

    response = client.post("/v1/jobs", content=chunked(), headers={"Content-Type": "multipart/form-data; boundary=x"})
    assert_problem(response, 413, "over-limit")


def test_jobs_item_by_its_file_name_while_it_runs_is_409_not_404(make_client: AppFactory) -> None:
    client = make_client(job_workers=0)
    job = client.post("/v1/jobs", params={"format": "json"}, files=job_files(("a",))).json()
    assert_problem(client.get(f"/v1/jobs/{job['id']}/items/a.json"), 409, "conflict")
    assert_problem(client.get(f"/v1/jobs/{job['id']}/items/a.bvh"), 404, "job-item-not-found")


def test_items_are_named_as_people_name_recordings_and_say_what_their_transcript_gave(http: httpx.Client) -> None:
    import unicodedata
    from urllib.parse import quote

    decomposed = unicodedata.normalize("NFD", "entrevista José")  # as some macOS tools send "é"
    tsv_with_a_gap = "0\t0.3\tso\n0.4\t0.6\t\n0.6\t0.9\tthere\n"  # a line without its word: skipped with a note
    files = [("audio", ("Take 1 (final).wav", speech_wav(1.0), "audio/wav")),
             ("transcript", ("Take 1 (final).tsv", tsv_with_a_gap, "text/plain")),
             ("audio", (f"{decomposed}.wav", speech_wav(1.0, seed=1), "audio/wav")),
             ("audio", ("会議.wav", speech_wav(1.0, seed=2), "audio/wav")),
             ("audio", ("🎤 take 2.wav", speech_wav(1.0, seed=3), "audio/wav"))]  # as a phone's recorder names it
    job = wait_for(http, http.post("/v1/jobs", params={"format": "json"}, files=files).json()["id"])
    items = {item["name"]: item for item in job["items"]}
    assert set(items) == {"Take 1 (final)", "entrevista José", "会議", "🎤 take 2"} and job["status"] == "succeeded", job
    assert items["Take 1 (final)"]["transcript_read"] == {"format": "genea-tsv", "words": 2,
                                                          "skipped": ["line 2 has no word and was skipped"]}
    assert items["会議"]["transcript_read"] == {"format": None, "words": 0, "skipped": []}
    assert http.get(f"/v1/jobs/{job['id']}/items/{quote(decomposed)}").status_code == 200  # as it was sent
    for name, item in items.items():
        assert item["result"] == f"/v1/jobs/{job['id']}/items/{quote(name)}"
        result = http.get(item["result"])
        assert result.status_code == 200 and result.json()["transcript"] == item["transcript_read"]
    names = zipfile.ZipFile(io.BytesIO(http.get(f"/v1/jobs/{job['id']}/results.zip").content)).namelist()
    assert sorted(names) == sorted([f"{name}.json" for name in items] + ["job.json"])
    disposition = http.get(items["会議"]["result"]).headers["content-disposition"]
    assert disposition == "attachment; filename=\"__.json\"; filename*=utf-8''%E4%BC%9A%E8%AD%B0.json"  # RFC 6266


@pytest.mark.parametrize(("name", "said"), [
    ("a?b.wav", "not usable as an item name"), ("a#b.wav", "not usable"), ('say "hi".wav', "not usable"),
    ("trailing .wav", "not usable"), ("zero\u200bwidth.wav", "not usable"), (".hidden.wav", "not usable"),
])
def test_item_names_that_break_urls_zips_or_windows_are_refused(http: httpx.Client, name: str, said: str) -> None:
    response = http.post("/v1/jobs", files=[("audio", (name, speech_wav(1.0), "audio/wav"))])
    assert said in assert_problem(response, 422, "invalid-job")["detail"]


@pytest.mark.parametrize("pair", [("Take", "take"), ("Ａ", "a"), ("ı", "I"), ("straße", "STRASSE")])
def test_item_names_equal_but_for_case_are_refused(http: httpx.Client, pair: tuple[str, str]) -> None:
    files = [("audio", (f"{name}.wav", speech_wav(1.0), "audio/wav")) for name in pair]
    assert "differ only in case" in assert_problem(http.post("/v1/jobs", files=files), 422, "invalid-job")["detail"]


def test_an_unreachable_job_store_is_a_503_that_names_it(make_client: AppFactory,
                                                          caplog: pytest.LogCaptureFixture) -> None:
    client = make_client(jobs_url="redis://127.0.0.1:1/0", job_workers=0)  # nothing listens on port 1
    for response in (client.get("/v1/jobs"), client.post("/v1/jobs", files=job_files(("a",))),
                     client.get("/v1/jobs/" + "0" * 32)):
        body = assert_problem(response, 503, "jobs-unavailable")
        assert "GESTURE_JOBS_URL" in body["detail"] and response.headers["Retry-After"] == "5"
    assert client.post("/v1/gestures", files={"audio": ("a.wav", speech_wav(1.0))}).status_code == 200  # serves on
    with caplog.at_level(logging.WARNING):
        assert client.get("/metrics").status_code == 200  # every scrape says so in a line, not a traceback
    said = [r for r in caplog.records if r.getMessage() == "job metrics unavailable"]
    assert said and all(r.exc_info is None for r in said)


def test_a_job_store_that_never_answers_is_a_503_within_seconds(make_client: AppFactory) -> None:
    """A Redis that takes connections and never replies held each job route for 10 s, and /metrics behind them."""
    import socket
    import threading

    listener = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []
    threading.Thread(target=lambda: [held.append(listener.accept()[0]) for _ in range(64)], daemon=True).start()
    try:
        client = make_client(jobs_url=f"redis://127.0.0.1:{listener.getsockname()[1]}/0", job_workers=0)
        start = time.monotonic()
        assert_problem(client.get("/v1/jobs"), 503, "jobs-unavailable")
        assert time.monotonic() - start < 6.0
    finally:
        listener.close()
        for connection in held:
            connection.close()


def test_only_so_many_job_submissions_are_read_at_once(model_store: Path, tmp_path: Path) -> None:
    """Each submission being read may spool half a gigabyte: past GESTURE_MAX_JOB_UPLOADS a new one is a 503
    before its body is read, and the place is free again once the upload before it ends."""
    import socket
    import sys

    srv = Server([sys.executable, "-m", "app", "--port", "{port}", "--model-store", str(model_store),
                  "--default-model", "tiny"],
                 {"GESTURE_DATA_DIR": str(tmp_path), "GESTURE_MAX_JOB_UPLOADS": "1", "GESTURE_JOB_WORKERS": "0"})
    try:
        srv.wait_ready()
        holder = socket.create_connection(("127.0.0.1", srv.port), timeout=10)
        holder.sendall(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nContent-Type: multipart/form-data; boundary=b\r\n"
                       b"Content-Length: 100000\r\n\r\n--b\r\n")  # and the rest never comes (for now)
        with httpx.Client(base_url=srv.url, timeout=10) as http:
            deadline = time.monotonic() + 10
            while (busy := http.post("/v1/jobs", files=job_files(("a",)))).status_code != 503:
                assert time.monotonic() < deadline, busy.text  # the holder's route has not begun reading yet
                time.sleep(0.05)
            assert "GESTURE_MAX_JOB_UPLOADS" in assert_problem(busy, 503, "busy")["detail"]
            assert busy.headers["retry-after"].isdigit()
            holder.close()  # the upload ends (cut short): its place is given back
            deadline = time.monotonic() + 10
            while (accepted := http.post("/v1/jobs", files=job_files(("a",)))).status_code == 503:
                assert time.monotonic() < deadline, accepted.text
                time.sleep(0.05)
            assert accepted.status_code == 202, accepted.text
    finally:
        srv.stop()


@pytest.mark.parametrize("path", ["/v1/jobs", "/v1/gestures"])
def test_a_part_sent_base64_is_refused_saying_so(http: httpx.Client, path: str) -> None:
    import base64

    body = (b'--b\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n'
            b"Content-Transfer-Encoding: base64\r\n\r\n" + base64.b64encode(speech_wav(1.0)) + b"\r\n--b--\r\n")
    response = http.post(path, content=body, headers={"Content-Type": "multipart/form-data; boundary=b"})
    assert "'audio' is sent with Content-Transfer-Encoding: base64" in assert_problem(response, 400, "bad-request")["detail"]


def test_an_item_larger_than_a_request_may_be_is_refused_naming_it(make_client: AppFactory) -> None:
    """An item is decoded as a request is, so the worker's memory is bounded as the service's: no item over
    GESTURE_MAX_UPLOAD_BYTES, though the job's body may be larger."""
    client = make_client(job_workers=0, max_upload_bytes=100_000)
    files = [("audio", ("small.wav", speech_wav(1.0), "audio/wav")), ("audio", ("long.wav", speech_wav(4.0), "audio/wav"))]
    body = assert_problem(client.post("/v1/jobs", files=files), 413, "over-limit")
    assert body["detail"].startswith(f"Item 'long': the WAV is {len(speech_wav(4.0)):,} bytes, over the 100,000 a request")
    assert body["item"] == "long"
    assert client.post("/v1/jobs", files=files[:1]).status_code == 202
