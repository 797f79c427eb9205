"""Contextual word vectors (ONNX BERT-family encoder) and their alignment to the 20 FPS frame clock.

Paper, Section III.B: words are encoded with their sentence as context, and frames take the vector of the
word spoken in them; frames without a word, and words "without semantic information", get fixed vectors.
Here those are the folder's silence vector (zeros: no real contextual vector is near the origin, so the
model can always tell "nobody speaks") and one filler vector shared by uh, um, like, ... (see
:data:`FILLER_WORDS`). Fillers are also left out of the context the other words see, so "I uh think" encodes
"I" and "think" as the fluent "I think" that the encoder was trained on.

Only onnxruntime and tokenizers are used, so the service runs without torch; the exporter builds the same
:class:`TextEncoder` around a torch forward to measure the ONNX export against it.
"""

from __future__ import annotations

import json
import math
import string
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from tokenizers import Encoding, Tokenizer

from app.errors import InvalidBundle, InvalidTranscript
from app.speech.audio import FPS
from app.speech.lazy_frames import LazyFrames
from app.speech.transcripts import Transcript, Word

# Hesitations carry no meaning to encode. "like" is here because the design lists it: as a filler it is far
# more common in spontaneous speech than as a verb, and the price is that the verb loses its context vector.
FILLER_WORDS = frozenset({"uh", "um", "umm", "uhm", "uhh", "er", "erm", "eh", "ah", "ahh", "hmm", "hm", "mm", "mhm", "like"})
INPUT_NAMES = ("input_ids", "attention_mask", "token_type_ids")
_PUNCTUATION = string.punctuation + "…“”‘’"
# Sub-word tokens a second of speech can hold: fast speech is 6 words a second, and this encoder's vocabulary
# splits a word of Russian or Arabic into 4-5 pieces (English: 1). A transcript over it holds runs of symbols or
# text that is not speech, and would cost the text encoder a window for every 128 of them.
MAX_TOKENS_PER_SECOND = 50
TOKEN_SLACK = 256

# feeds {input_ids, attention_mask, token_type_ids}: (batch, tokens) int64 -> last hidden state (batch, tokens, dim)
Forward = Callable[[dict[str, np.ndarray]], np.ndarray]


def token_budget(seconds: float) -> int:
    """The most sub-word tokens the words of ``seconds`` of speech are allowed."""
    return int(MAX_TOKENS_PER_SECOND * seconds) + TOKEN_SLACK


def is_filler(word: str) -> bool:
    """True for hesitation words, whatever their case or the punctuation an ASR glued to them ("Um,")."""
    return word.strip().strip(_PUNCTUATION).lower() in FILLER_WORDS


def plan_windows(counts: Sequence[int], budget: int) -> tuple[list[tuple[int, int]], list[int]]:
    """Split words (with ``counts`` sub-word tokens each) into windows of at most ``budget`` tokens.

    Windows overlap by about half, and each word is taken from the window where it has the most context on
    its worse side, so no word sits at a cut. Returns the windows as word ranges [start, end) and, for each
    word, the index of the window it is read from.
    """
    n = len(counts)
    windows: list[tuple[int, int]] = []
    start = 0
    while start < n:
        end, total = start, 0
        while end < n and (total + counts[end] <= budget or end == start):  # a giant word still gets a window
            total += counts[end]
            end += 1
        windows.append((start, end))
        if end >= n:
            break
        half, nxt = 0, start
        while nxt < end - 1 and half + counts[nxt] <= total // 2:
            half += counts[nxt]
            nxt += 1
        start = max(nxt, start + 1)
    owner = [0] * n
    best = [-1.0] * n
    for index, (first, last) in enumerate(windows):
        before = 0
        total = sum(counts[first:last])
        for i in range(first, last):
            # The transcript's own ends are not cuts: nothing is missing there.
            left = math.inf if first == 0 else before
            right = math.inf if last == n else total - before - counts[i]
            score = min(left, right)
            if score > best[i]:
                best[i], owner[i] = score, index
            before += counts[i]
    return windows, owner


class TextEncoder:
    """A BERT-family encoder giving one contextual vector per word, plus the fixed silence and filler vectors."""

    def __init__(
        self,
        tokenizer: Tokenizer,
        forward: Forward,
        *,
        id: str,
        dim: int,
        max_length: int,
        silence_vector: np.ndarray,
        filler_vector: np.ndarray,
        windows_per_batch: int = 2,  # measured: fastest, and attention memory grows with the batch
    ) -> None:
        self.tokenizer = tokenizer
        # Padding or truncation saved in tokenizer.json would shift word_ids; windows do the limiting here.
        self.tokenizer.no_padding()
        self.tokenizer.no_truncation()
        self.forward = forward
        self.id = id
        self.dim = dim
        self.max_length = max_length
        self.silence_vector = np.asarray(silence_vector, dtype=np.float32).reshape(dim)
        self.filler_vector = np.asarray(filler_vector, dtype=np.float32).reshape(dim)
        self.windows_per_batch = windows_per_batch
        self._specials = tokenizer.num_special_tokens_to_add(is_pair=False)

    @classmethod
    def load(cls, folder: Path, *, threads: int = 1) -> TextEncoder:
        """Load model.onnx, tokenizer.json and encoder.json; ``threads`` bounds the session's intra-op pool."""
        import onnxruntime as ort  # imported here: the transcript-only paths of app.speech do not need it

        folder = Path(folder)
        missing = [name for name in ("model.onnx", "tokenizer.json", "encoder.json") if not (folder / name).is_file()]
        if missing:
            raise InvalidBundle(
                f"The text encoder folder {folder} lacks {', '.join(missing)}; export it with "
                f"`python -m exporter text-encoder --out {folder}`."
            )
        try:
            meta = json.loads((folder / "encoder.json").read_text(encoding="utf-8"))
            tokenizer = Tokenizer.from_file(str(folder / "tokenizer.json"))
            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
            # A server shares its cores with other requests; spinning threads would burn them while idle.
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            session = ort.InferenceSession(str(folder / "model.onnx"), options, providers=["CPUExecutionProvider"])
            dim = int(meta["dim"])
            silence, filler = meta["silence"]["vector"], meta["filler"]["vector"]
        except Exception as exc:  # json, tokenizers and onnxruntime each raise their own classes
            raise InvalidBundle(f"The text encoder in {folder} cannot be loaded ({exc}); export it again.") from exc
        wanted = {i.name for i in session.get_inputs()}
        output = session.get_outputs()[0].name

        def forward(feeds: dict[str, np.ndarray]) -> np.ndarray:
            return session.run([output], {k: v for k, v in feeds.items() if k in wanted})[0]

        return cls(
            tokenizer, forward, id=str(meta["id"]), dim=dim, max_length=int(meta["max_length"]),
            silence_vector=np.asarray(silence, dtype=np.float32), filler_vector=np.asarray(filler, dtype=np.float32),
        )

    def word_vectors(self, words: Sequence[str]) -> np.ndarray:
        """(n_words, dim) float32: fillers get the filler vector, the other words are encoded with each other as context."""
        return self.lazy_word_vectors(words).get(np.arange(len(words)))

    def lazy_word_vectors(self, words: Sequence[str], reuse: WordVectors | None = None, reusable: bool = False,
                          max_tokens: int | None = None) -> WordVectors:
        """The same vectors as :meth:`word_vectors`, each window encoded only when one of its words is asked for.

        ``reuse``: the vectors of an earlier word list (live input, before its latest words): batches of windows
        that hold the same words are taken from it, not encoded again, where that list was ``reusable`` (which
        keeps each window's vectors, about twice the words' own). ``max_tokens``: words that make more sub-word
        tokens are refused (InvalidTranscript) before any window is encoded (see token_budget).
        """
        return WordVectors(self, words, reuse, reusable, max_tokens)

    def contextual_vectors(self, words: Sequence[str]) -> np.ndarray:
        """(n_words, dim): the mean last-layer vector of each word's sub-words, every word seen in context.

        A word with no sub-word tokens at all (only characters the tokenizer drops) gets the silence vector.
        """
        return ContextualPlan(self, words).get(np.arange(len(words)))

    def _feeds(self, encodings: list[Encoding]) -> tuple[dict[str, np.ndarray], list[np.ndarray]]:
        """Pad a batch of window encodings; windows past max_length (one giant word) keep their final special token."""
        rows = []
        for enc in encodings:
            ids, types, wids = list(enc.ids), list(enc.type_ids), [-1 if i is None else i for i in enc.word_ids]
            if len(ids) > self.max_length:
                keep = self.max_length - 1
                ids, types, wids = ids[:keep] + ids[-1:], types[:keep] + types[-1:], wids[:keep] + [-1]
            rows.append((ids, types, wids))
        width = max(len(r[0]) for r in rows)
        shape = (len(rows), width)
        input_ids, token_types, mask = np.zeros(shape, np.int64), np.zeros(shape, np.int64), np.zeros(shape, np.int64)
        word_ids = []
        for r, (ids, types, wids) in enumerate(rows):
            input_ids[r, : len(ids)], token_types[r, : len(ids)], mask[r, : len(ids)] = ids, types, 1
            word_ids.append(np.array(wids + [-1] * (width - len(ids)), dtype=np.int64))
        return {"input_ids": input_ids, "attention_mask": mask, "token_type_ids": token_types}, word_ids


class ContextualPlan:
    """Words split into overlapping token windows (tokenised once); windows are encoded on demand.

    Windows run in fixed batches, so vectors computed piecemeal are bit-identical to vectors computed
    all at once: the first window alone (the first words are wanted first), then ``windows_per_batch``.
    A batch's result depends only on the words of its windows, so a plan for more words (a live session's
    next words) takes the batches it shares with the plan before it from there.
    """

    def __init__(self, encoder: TextEncoder, words: Sequence[str], reuse: ContextualPlan | None = None,
                 reusable: bool = False, max_tokens: int | None = None) -> None:
        self._encoder = encoder
        self.vectors = np.tile(encoder.silence_vector, (len(words), 1))
        self._owner = np.zeros(len(words), dtype=np.int64)
        self._windows: list[tuple[int, int]] = []
        self._encodings: list[Encoding] = []
        if words:
            words = [w if w.strip() else "" for w in words]
            probe = encoder.tokenizer.encode(list(words), is_pretokenized=True, add_special_tokens=False)
            word_ids = np.array([-1 if i is None else i for i in probe.word_ids], dtype=np.int64)
            counts = np.bincount(word_ids[word_ids >= 0], minlength=len(words)).tolist()
            if max_tokens is not None and len(word_ids) > max_tokens:
                raise InvalidTranscript(
                    f"The transcript's {len(words)} words (fillers aside) make {len(word_ids)} sub-word tokens for the text encoder, "
                    f"more than the {max_tokens} that speech of this length holds ({MAX_TOKENS_PER_SECOND} a second); "
                    "send the words that are spoken, not runs of symbols or other text.")
            self._windows, owner = plan_windows(counts, max(1, encoder.max_length - encoder._specials))
            self._owner = np.asarray(owner, dtype=np.int64)
            self._encodings = encoder.tokenizer.encode_batch([list(words[a:b]) for a, b in self._windows],
                                                             is_pretokenized=True)
        size, n = encoder.windows_per_batch, len(self._windows)
        self._batches = [range(0, min(1, n))] + [range(a, min(a + size, n)) for a in range(1, n, size)]
        self._batch_of = np.zeros(n, dtype=np.int64)
        for index, batch in enumerate(self._batches):
            self._batch_of[batch.start : batch.stop] = index
        # Each batch's words, window by window: what its result depends on (made only where plans are shared).
        self._keys = ([tuple(tuple(words[a:b]) for a, b in (self._windows[k] for k in batch)) for batch in self._batches]
                      if reusable or reuse is not None else [])
        self._done: set[int] = set()  # batches encoded
        self._means: dict[int, list[np.ndarray]] = {}  # batch -> each window's word vectors, kept when reusable
        self._reusable = reusable
        if reuse is not None:
            done = {reuse._keys[i]: means for i, means in reuse._means.items()}
            for index, key in enumerate(self._keys):
                if key in done:
                    self._keep(index, done[key])

    def get(self, indices: np.ndarray) -> np.ndarray:
        """(len(indices), dim) vectors of the words at ``indices``, encoding the batches they need."""
        indices = np.asarray(indices, dtype=np.int64)
        for batch in np.unique(self._batch_of[self._owner[indices]]) if len(indices) else ():
            if batch not in self._done:
                self._keep(int(batch), self._run(self._batches[batch]))
        return self.vectors[indices]

    def _keep(self, index: int, means: list[np.ndarray]) -> None:
        """Take a batch's window vectors: each word from the window the plan reads it from."""
        self._done.add(index)
        if self._reusable:
            self._means[index] = means
        for k, window in zip(self._batches[index], means):
            start, end = self._windows[k]
            owned = self._owner[start:end] == k
            self.vectors[start:end][owned] = window[owned]

    def _run(self, batch: range) -> list[np.ndarray]:
        """Each window's word vectors: the mean of a word's sub-word vectors (silence: no sub-words)."""
        encoder = self._encoder
        feeds, batch_word_ids = encoder._feeds([self._encodings[k] for k in batch])
        hidden = encoder.forward(feeds)  # (windows, tokens, dim)
        out = []
        for row, k in enumerate(batch):
            start, end = self._windows[k]
            local = batch_word_ids[row]
            valid = local >= 0
            sums = np.zeros((end - start, encoder.dim), dtype=np.float64)
            np.add.at(sums, local[valid], hidden[row][valid])
            n_tokens = np.bincount(local[valid], minlength=end - start)
            means = np.tile(encoder.silence_vector, (end - start, 1))
            spoken = n_tokens > 0
            means[spoken] = sums[spoken] / n_tokens[spoken, None]
            out.append(means)
        return out


class WordVectors:
    """A transcript's word vectors (fillers: the filler vector), encoded window by window when asked for."""

    def __init__(self, encoder: TextEncoder, words: Sequence[str], reuse: WordVectors | None = None,
                 reusable: bool = False, max_tokens: int | None = None) -> None:
        self._filler = encoder.filler_vector
        content = [i for i, w in enumerate(words) if not is_filler(w)]
        self._position = np.full(len(words), -1, dtype=np.int64)  # index among the content words
        self._position[content] = np.arange(len(content))
        self._plan = ContextualPlan(encoder, [words[i] for i in content], reuse._plan if reuse is not None else None,
                                    reusable, max_tokens)

    def get(self, indices: np.ndarray) -> np.ndarray:
        """(len(indices), dim) float32 vectors of the words at ``indices``."""
        position = self._position[np.asarray(indices, dtype=np.int64)]
        out = np.tile(self._filler.astype(np.float32), (len(position), 1))
        content = position >= 0
        if content.any():
            out[content] = self._plan.get(position[content])
        return out


def frame_words(words: Sequence[Word], n_frames: int, fps: int = FPS) -> np.ndarray:
    """(n_frames,) int: the index of the word spoken at each frame centre (i / fps s), or -1 for silence.

    A word shorter than a frame that no centre falls in still takes its nearest frame, when no word has it.
    """
    owner = np.full(n_frames, -1, dtype=np.int64)
    eps = 1e-6  # times are given to the millisecond at best; this keeps 0.35 * 20 from rounding up to 7.000001
    unplaced = []
    for index, word in enumerate(words):
        first = max(0, math.ceil(word.start * fps - eps))
        last = min(n_frames, math.ceil(word.end * fps - eps))  # centres strictly before the end
        span = owner[first:last]
        free = span < 0
        if last > first:
            span[free] = index  # an earlier word keeps a frame it already has (overlaps are within 10 ms)
        else:
            unplaced.append(index)
    for index in unplaced:
        middle = (words[index].start + words[index].end) / 2
        frame = min(max(round(middle * fps), 0), n_frames - 1)
        if n_frames and owner[frame] < 0:
            owner[frame] = index
    return owner


class TextFrames(LazyFrames):
    """(n_frames, dim) float32 frame vectors (the word spoken at each frame centre, else silence), computed
    in frame order as rows are asked for, so the first frames of a long utterance need only its first words.

    ``transform`` (the model's normalisation) is applied to each row once.
    """

    def __init__(self, words: Sequence[Word], n_frames: int, encoder: TextEncoder, fps: int = FPS,
                 transform: Callable[[np.ndarray], np.ndarray] = lambda rows: rows) -> None:
        super().__init__(n_frames, encoder.dim)
        self._owner = frame_words(words, n_frames, fps)
        budget = token_budget(n_frames / fps)
        self._vectors = encoder.lazy_word_vectors([w.word for w in words], max_tokens=budget) if words else None
        self._silence = np.asarray(transform(encoder.silence_vector.astype(np.float32)[None]), np.float32)[0]
        self._transform = transform

    def _compute(self, start: int, stop: int, out: np.ndarray) -> None:
        owner = self._owner[start:stop]
        out[:] = self._silence
        spoken = owner >= 0
        if spoken.any() and self._vectors is not None:
            out[spoken] = self._transform(self._vectors.get(owner[spoken]))


def text_frames(transcript: Transcript | Sequence[Word], n_frames: int, encoder: TextEncoder, fps: int = FPS) -> np.ndarray:
    """(n_frames, dim) float32: each frame the vector of the word spoken at its centre, else the silence vector."""
    words = transcript.words if isinstance(transcript, Transcript) else tuple(transcript)
    return np.asarray(TextFrames(words, n_frames, encoder, fps))
