"""GestureModel: a verified bundle, its ONNX sessions and the autoregressive pose loop.

The generator is split in two graphs (see DESIGN §5): the speech encoder does not depend on the poses;
the pose decoder (FiLM from the previous poses + output layer) is a few small matmuls and runs once per
frame, fed its own previous outputs; its rollout graph (a Scan of the same nodes) runs that loop over a
block of frames in one call, where a bundle has it. Frame t of the speech code sees only input frames t - past ..
t + future - 1, so the encoder runs over blocks with that halo and gives exactly the whole-utterance
result: memory stays bounded at any length, and the pose loop starts after the first, short block.
Without the rollout the per-frame path is kept lean: a preallocated history buffer shifted in place, one
plain ``run`` per frame (IOBinding was measured slower for a graph this small: ~270 µs vs ~50 µs per frame).
The rollout halves the loop's time (600 frames: 7 ms vs 14 ms) and holds the GIL once per block, not per frame.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from app.errors import InvalidBundle, InvalidMotion
from app.inference.bundle import (
    POSE_DECODER,
    POSE_ROLLOUT,
    SKELETON,
    SPEECH_ENCODER,
    open_session,
    session_options,
    text_encoder_folder,
    verify_bundle,
)
from app.inference.features import FeatureExtractor, SpeechFeatures
from app.inference.smoothing import Smoother
from app.motion.joints import driven_joints
from app.motion.bvh import Motion, read_bvh
from app.speech.audio import Audio
from app.speech.text import TextEncoder
from app.speech.transcripts import Transcript


log = logging.getLogger("app.inference")

FIRST_BLOCK = 20  # frames of the first encoder block (1 s at 20 FPS): a short wait for the first pose
# Frames of the later blocks (5 s): ~15 MB of working memory each, and small enough that side-by-side blocks
# share the work of a 30-s utterance evenly (measured as fast as 200-frame blocks on one thread).
ENCODER_BLOCK = 100
POSE_BLOCK = 40  # poses handed on together (2 s of motion, about 1 ms of compute): per-block costs are shared


def encoder_blocks(frames: int, first: int = FIRST_BLOCK, size: int = ENCODER_BLOCK) -> Iterator[tuple[int, int]]:
    """[start, stop) frame ranges covering 0 .. frames: one short block, then long ones."""
    start, step = 0, first
    while start < frames:
        yield start, min(frames, start + step)
        start, step = start + step, size


def noise_for(seed: int | list[int], frames: int, dim: int, correlation: float = 0.0) -> np.ndarray:
    """The generator's noise for a seed (contract: one standard-normal draw of shape (frames, dim), then
    ``correlated`` along the frames with the bundle's ``noise_correlation``)."""
    return correlated(np.random.default_rng(seed).standard_normal((frames, dim), dtype=np.float32), correlation)


def correlated(white: np.ndarray, correlation: float, last: np.ndarray | None = None) -> np.ndarray:
    """Unit-variance AR(1) noise from white rows (axis -2 is time): n_t = ρ n_{t-1} + √(1 - ρ²) w_t.

    Why: white noise in every frame makes the generator's output tremble from frame to frame; noise that
    drifts (ρ = 0.9: about half a second at 20 FPS) varies the gestures instead. It is causal, so live input
    continues it from ``last`` (the row before ``white``); without ``last`` the first row is w_0 itself, the
    stationary start. ρ = 0 returns ``white`` unchanged (bundles from before the setting).
    """
    if correlation == 0.0 or white.shape[-2] == 0:
        return white
    out = np.empty_like(white)
    gain = np.float32(np.sqrt(1.0 - correlation * correlation))
    rho = np.float32(correlation)
    previous = white[..., 0, :] if last is None else rho * last + gain * white[..., 0, :]
    out[..., 0, :] = previous
    for t in range(1, white.shape[-2]):
        previous = rho * previous + gain * white[..., t, :]
        out[..., t, :] = previous
    return out


class GestureModel:
    """One loaded, verified bundle: speech features in, denormalised (45,) expmap frames out."""

    def __init__(
        self,
        folder: Path,
        manifest: dict[str, Any],
        speech_encoder: ort.InferenceSession,
        pose_decoder: ort.InferenceSession,
        template: Motion,
        text_encoder: TextEncoder | None,
        pose_rollout: ort.InferenceSession | None = None,
        lanes: int = 1,
    ) -> None:
        self.folder = folder
        self.manifest = manifest
        self.name: str = manifest["name"]
        self.version: str = manifest["version"]
        self.joints: tuple[str, ...] = tuple(manifest["joints"])
        self.fps: int = int(manifest["fps"])
        self.template = template
        self.text_encoder = text_encoder
        self.noise_dim: int = int(manifest["noise_dim"])
        self.noise_correlation: float = float(manifest.get("noise_correlation", 0.0))
        self.smoothing: float = float(manifest.get("smoothing_sigma", 0.0))  # frames; 0 = the raw rollout
        self.pose_dim: int = int(manifest["pose_dim"])
        self.previous_poses: int = int(manifest["previous_poses"])
        self.past: int = int(manifest["window"]["past"])
        self.future: int = int(manifest["window"]["future"])
        # "runtime": the graph takes each frame's context and we pad the edges; "graph": it pads by itself.
        self.edges: str = str(manifest["window"].get("edges", "graph"))
        self._encoder = speech_encoder
        # Threads that encode blocks side by side for a request that runs alone, each on the one-thread
        # session (an ORT session may run on several threads at once). Results are identical to one lane;
        # ORT's own intra-op threads were slower here (their spinning took the cores the lanes now use).
        self.lanes = max(1, int(lanes))
        self._lane_pool = ThreadPoolExecutor(self.lanes, thread_name_prefix="encoder") if self.lanes > 1 else None
        self._decoder = pose_decoder
        self._rollout = pose_rollout
        self._features = FeatureExtractor(manifest, text_encoder)
        motion = manifest["normalisation"]["motion"]
        # p = p_norm * scale + mean (float64 so the returned radians carry no extra float32 rounding).
        self._scale = np.asarray(motion["scale"], dtype=np.float64)
        self._mean = np.asarray(motion["mean"], dtype=np.float64)
        if self._scale.shape != (self.pose_dim,) or self._mean.shape != (self.pose_dim,):
            raise InvalidBundle(f"normalisation.motion of {folder} does not have {self.pose_dim} values.")
        # The mean pose normalised: zeros when the manifest's mean pose is the motion mean, as exported.
        start = (np.asarray(manifest["mean_pose"], dtype=np.float64) - self._mean) / self._scale
        self._start = start.astype(np.float32)

    @classmethod
    def load(cls, folder: Path, *, threads: int = 1) -> "GestureModel":
        """Verify schema, keys and every sha256 (incl. the shared text encoder), then open the sessions.

        ``threads``: speech-encoder blocks computed side by side while one request is generating (else one).
        """
        folder = Path(folder)
        manifest = verify_bundle(folder)
        encoder = open_session(folder / SPEECH_ENCODER, session_options(1))
        # The per-frame decoder is ~0.2 MFLOP: a thread pool's hand-offs cost more than they save
        # (measured: 54 µs/frame on 1 thread vs 155-235 µs/frame on 2), so it always runs on the caller's thread.
        decoder = open_session(folder / POSE_DECODER, session_options(1))
        _check_io(encoder, ("text", "audio", "noise"), "speech", folder / SPEECH_ENCODER)
        _check_io(decoder, ("speech", "previous"), "pose", folder / POSE_DECODER)
        rollout = None
        if POSE_ROLLOUT in manifest["files"]:  # verified with the rest; bundles without it loop per frame
            rollout = open_session(folder / POSE_ROLLOUT, session_options(1))
            for output in ("poses", "last"):
                _check_io(rollout, ("speech", "previous"), output, folder / POSE_ROLLOUT)
        try:
            template = read_bvh(folder / SKELETON)  # its errors (an unreadable file among them) name the file
        except InvalidMotion as exc:
            raise InvalidBundle(f"not a usable skeleton template: {exc.detail}") from exc
        try:
            driven_joints(template.skeleton, manifest["joints"])  # checked here, or encoding fails per request
            if template.n_frames < 1:  # its first frame gives every channel the model does not drive
                raise InvalidMotion("it has no frame ('Frames: 0'); the first frame holds the rest values of the "
                                    "channels the model does not drive: re-export the bundle")
        except InvalidMotion as exc:
            raise InvalidBundle(f"{folder / SKELETON}: not a usable skeleton template: {exc.detail}") from exc
        text_encoder = None
        text_folder = text_encoder_folder(folder, manifest)
        if text_folder is not None and manifest["features"]["use_text"]:
            try:
                text_encoder = TextEncoder.load(text_folder)
            except Exception as exc:
                raise InvalidBundle(f"text encoder {text_folder} cannot be loaded: {exc}") from exc
            if text_encoder.dim != manifest["features"]["text_dim"]:
                raise InvalidBundle(
                    f"text encoder {text_folder} gives {text_encoder.dim}-dim vectors, "
                    f"the model takes {manifest['features']['text_dim']}."
                )
        return cls(folder, manifest, encoder, decoder, template, text_encoder, pose_rollout=rollout, lanes=threads)

    def speech_features(self, audio: Audio, transcript: Transcript | None) -> SpeechFeatures:
        """Normalised generator inputs for decoded audio and an optional transcript (None → silence)."""
        return self._features(audio, transcript)

    def features_from_frames(self, text: np.ndarray, audio: np.ndarray, duration: float) -> SpeechFeatures:
        """Normalised inputs from raw text and audio frames computed elsewhere (evaluation on a features folder)."""
        return self._features.from_frames(text, audio, duration)

    def encode(self, speech: SpeechFeatures, seed: int) -> np.ndarray:
        """The whole speech code at once: (frames, speech_dim) float32 (tests, parity, benchmarks)."""
        blocks = list(self.encode_blocks(speech, seed))
        return np.concatenate(blocks) if blocks else np.empty((0, int(self.manifest["speech_dim"])), np.float32)

    def encode_blocks(self, speech: SpeechFeatures, seed: int, first: int = FIRST_BLOCK,
                      size: int = ENCODER_BLOCK, alone: Callable[[], bool] = lambda: True) -> Iterator[np.ndarray]:
        """The speech code block by block, each exactly the whole-utterance result for its frames.

        While ``alone()`` (no other request generating) up to ``lanes`` blocks are encoded side by side,
        ahead of the consumer, which meanwhile decodes the poses of the block before: a lone 30-s request
        encodes in about half the time on two cores. The inputs are cut here, in block order, on the
        caller's thread (text vectors are computed lazily, in frame order); the lanes only run the graph.
        A consumer that stops early leaves at most ``lanes`` blocks computed for nothing.
        """
        frames = speech.frames
        noise = noise_for(seed, frames, self.noise_dim, self.noise_correlation)  # one draw for the utterance: seeds do not depend on blocks
        todo = deque(encoder_blocks(frames, first, size))
        ahead: deque[Future[np.ndarray]] = deque()
        try:
            while todo or ahead:
                while todo and self._lane_pool is not None and len(ahead) < self.lanes and alone():
                    feeds, keep = self._encoder_inputs(speech.text, speech.audio, noise, *todo.popleft(), frames)
                    ahead.append(self._lane_pool.submit(self._run_encoder, feeds, keep))
                if ahead:
                    yield ahead.popleft().result()
                else:
                    yield self._run_encoder(*self._encoder_inputs(speech.text, speech.audio, noise, *todo.popleft(),
                                                                  frames))
        finally:
            for future in ahead:
                future.cancel()

    def encode_range(self, text: Any, audio: Any, noise: np.ndarray, start: int, stop: int, frames: int) -> np.ndarray:
        """Speech code of frames [start, stop) from inputs that hold frames 0 .. frames - 1 (sliceable rows).

        Reads input frames start - past .. stop + future - 2 only (a live stream calls it as soon as those
        exist, with ``frames`` the count it holds).
        """
        return self._run_encoder(*self._encoder_inputs(text, audio, noise, start, stop, frames))

    def _encoder_inputs(self, text: Any, audio: Any, noise: np.ndarray, start: int, stop: int,
                        frames: int) -> tuple[dict[str, np.ndarray], slice]:
        """The graph's feeds for block [start, stop) and the rows of its output that belong to the block.

        Block [start, stop) needs input frames start - past .. stop + future - 2. A graph that takes the
        context gets exactly those, zeros (the mean) beyond the utterance; one that pads by itself gets
        them cut at the edges and its extra output rows are dropped.
        """
        before, after = self.past, self.future - 1
        lo, hi = start - before, stop + after
        real_lo, real_hi = max(0, lo), min(frames, hi)
        parts = (text[real_lo:real_hi], audio[real_lo:real_hi], noise[real_lo:real_hi])
        if self.edges == "runtime":
            parts = tuple(_zero_padded(x, real_lo - lo, hi - real_hi) for x in parts)
        keep = slice(0, stop - start) if self.edges == "runtime" else slice(start - real_lo, stop - real_lo)
        return dict(zip(("text", "audio", "noise"), (x[None] for x in parts))), keep

    def _run_encoder(self, feeds: dict[str, np.ndarray], keep: slice) -> np.ndarray:
        (encoded,) = self._encoder.run(["speech"], feeds)
        return np.ascontiguousarray(encoded[0, keep])

    def generate(self, speech: SpeechFeatures, seed: int, block: int = POSE_BLOCK,
                 alone: Callable[[], bool] = lambda: True) -> Iterator[np.ndarray]:
        """Yield denormalised float64 expmap frames in blocks of at most ``block``, (n, pose_dim), as made.

        Lazy: nothing runs until the first block is asked for, and each later block is computed only
        when the consumer asks, so a streaming response sends one block while the next is not yet made.
        ``alone``: see :meth:`encode_blocks` (a server passes whether other requests are in progress).
        """
        loop, smoother = PoseLoop(self), Smoother(self.smoothing, self.pose_dim)
        for encoded in self.encode_blocks(speech, seed, alone=alone):
            for start in range(0, len(encoded), block):
                poses = smoother.push(loop.run(encoded[start : start + block]))
                if len(poses):
                    yield poses
        rest = smoother.finish()
        if len(rest):
            yield rest

    def generate_all(self, speech: SpeechFeatures, seed: int) -> np.ndarray:
        """The whole rollout as one (frames, pose_dim) float64 array."""
        blocks = list(self.generate(speech, seed, block=ENCODER_BLOCK))
        return np.concatenate(blocks) if blocks else np.empty((0, self.pose_dim), dtype=np.float64)


class PoseLoop:
    """The autoregressive pose decoder of one utterance: speech code rows in, denormalised poses out.

    Fed its own outputs: previous = [p(t-k), ..., p(t-1)] normalised, oldest first, from the mean pose.
    """

    def __init__(self, model: GestureModel) -> None:
        self._model = model
        self._previous = np.tile(model._start, model.previous_poses)[None].copy()  # (1, k*dim) float32

    def run(self, encoded: np.ndarray) -> np.ndarray:
        """(n, speech_dim) code rows → (n, pose_dim) float64 expmap frames: one rollout call, or one per frame."""
        model, dim = self._model, self._model.pose_dim
        if not len(encoded):
            return np.empty((0, dim), dtype=np.float64)
        if model._rollout is not None:
            poses, self._previous = model._rollout.run(["poses", "last"], {"speech": encoded, "previous": self._previous})
            return poses * model._scale + model._mean
        window = self._previous[0]
        run, outputs = model._decoder.run, ["pose"]
        feeds = {"speech": encoded[0:1], "previous": self._previous}
        out = np.empty((len(encoded), dim), dtype=np.float32)
        for k in range(len(encoded)):
            feeds["speech"] = encoded[k : k + 1]
            pose = run(outputs, feeds)[0][0]  # (dim,) normalised
            # Shift the history left in place and append the new pose (no new arrays per frame).
            window[:-dim] = window[dim:]
            window[-dim:] = pose
            out[k] = pose
        return out * model._scale + model._mean


def _zero_padded(x: np.ndarray, before: int, after: int) -> np.ndarray:
    """Rows of zeros before and after (normalised features: zero is the mean, as in training)."""
    if not (before or after):
        return x
    out = np.zeros((before + len(x) + after, x.shape[1]), dtype=np.float32)
    out[before : before + len(x)] = x
    return out


def _check_io(session: ort.InferenceSession, inputs: tuple[str, ...], output: str, path: Path) -> None:
    """Refuse a graph whose input/output names differ from the bundle format instead of failing per request."""
    have = {i.name for i in session.get_inputs()}
    outs = {o.name for o in session.get_outputs()}
    if set(inputs) - have or output not in outs:
        raise InvalidBundle(
            f"{path} has inputs {sorted(have)} and outputs {sorted(outs)}; expected inputs {list(inputs)} "
            f"and output {output!r}. Re-export the bundle."
        )
