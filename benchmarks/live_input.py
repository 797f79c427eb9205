"""CPU time of a live session: how words sent in many messages, early or as spoken, cost against words sent at once.

Run: python -m benchmarks.live_input [--seconds 120] [--chunk 0.1]
Feeds a LiveGenerator (no server) speech-like 16 kHz audio in chunks as fast as it takes them, with a word
every 0.3 s, and prints the process CPU time per second of audio for each way of sending the words.
Each words message re-plans the text encoder's windows (contextual vectors depend on the words after
them); the windows that hold the same words as before are reused, the changed ones are encoded again.
"""

from __future__ import annotations

import argparse
import os
import time

from app.inference import GestureModel
from app.inference.live import LiveGenerator
from app.settings import DEFAULT_MODEL_STORE
from app.speech.timed_words import RawWord
from benchmarks.timing import speechlike

VOCAB = "so I think that we should all go there now because it is late and the weather is fine today".split()


def session_cpu(model: GestureModel, pcm: bytes, words: list[RawWord], per_message: int, lead: float,
                chunk: float) -> tuple[float, int]:
    """(CPU seconds, frames) of one session: words sent ``per_message`` at a time, ``lead`` s before they start."""
    live = LiveGenerator(model, 1, sample_rate=16000, channels=1, encoding="pcm_s16le", max_seconds=3600,
                         max_words=100_000)
    step = int(16000 * chunk) * 2
    start, sent, frames = time.process_time(), 0, 0
    for at in range(0, len(pcm), step):
        now = at / 32000
        while sent < len(words) and words[sent].start < now + lead:
            live.add_words(words[sent : sent + per_message])
            sent += per_message
        frames += len(live.add_audio(pcm[at : at + step]))
    frames += len(live.finish())
    return time.process_time() - start, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--chunk", type=float, default=0.1, help="seconds of audio per binary message")
    args = parser.parse_args()
    model = GestureModel.load(DEFAULT_MODEL_STORE / "demo")
    pcm = (speechlike(args.seconds, 16000)[:, 0] * 32767).astype("<i2").tobytes()
    words = [RawWord(VOCAB[i % len(VOCAB)], 0.3 * i, 0.3 * i + 0.25, f"word {i}") for i in range(int(args.seconds / 0.3) - 4)]
    print(f"{args.seconds:g} s of audio in {args.chunk * 1000:g}-ms chunks, {len(words)} words, "
          f"load {os.getloadavg()[0]:.1f}")
    for label, per, lead in (("all words before the audio", len(words), 1e9),
                             ("one word a message, 60 s early", 1, 60.0),
                             ("one word a message, as spoken", 1, 0.0),
                             ("ten words a message, as spoken", 10, 0.0)):
        cpu, frames = session_cpu(model, pcm, words, per, lead, args.chunk)
        print(f"{label:32s} {cpu:6.2f} s CPU  {cpu / args.seconds * 1000:6.1f} ms per second of audio  {frames} frames")


if __name__ == "__main__":
    main()
