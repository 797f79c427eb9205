"""GestureModel: a verified bundle, its ONNX sessions and the autoregressive pose loop.

The generator is split in two graphs (see DESIGN §5): the speech encoder does not depend on the poses
and runs once over the whole utterance; the pose decoder (FiLM from the previous poses + output layer)
is a few small matmuls and runs once per frame, fed its own previous outputs. The per-frame path is
kept lean: a preallocated history buffer shifted in place, one plain ``run`` per frame (IOBinding was
measured slower for a graph this small: ~270 µs vs ~50 µs per frame).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from app.errors import InvalidBundle, InvalidMotion
from app.inference.bundle import (
    POSE_DECODER,
    SKELETON,
    SPEECH_ENCODER,
    open_session,
    session_options,
    text_encoder_folder,
    verify_bundle,
)
from app.inference.features import FeatureExtractor, SpeechFeatures
from app.motion.joints import select_joints
from app.motion.bvh import Motion, read_bvh
from app.speech.audio import Audio
from app.speech.text import TextEncoder
from app.speech.transcripts import Transcript


def noise_for(seed: int, frames: int, dim: int) -> np.ndarray:
    """The generator's noise for a seed (contract: one standard-normal draw of shape (frames, dim))."""
    return np.random.default_rng(seed).standard_normal((frames, dim), dtype=np.float32)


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
        self.pose_dim: int = int(manifest["pose_dim"])
        self.previous_poses: int = int(manifest["previous_poses"])
        self._encoder = speech_encoder
        self._decoder = pose_decoder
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
        """Verify schema, keys and every sha256 (incl. the shared text encoder), then open the sessions."""
        folder = Path(folder)
        manifest = verify_bundle(folder)
        encoder = open_session(folder / SPEECH_ENCODER, session_options(threads))
        # The per-frame decoder is ~0.2 MFLOP: a thread pool's hand-offs cost more than they save
        # (measured: 54 µs/frame on 1 thread vs 155-235 µs/frame on 2), so it always runs on the caller's thread.
        decoder = open_session(folder / POSE_DECODER, session_options(1))
        _check_io(encoder, ("text", "audio", "noise"), "speech", folder / SPEECH_ENCODER)
        _check_io(decoder, ("speech", "previous"), "pose", folder / POSE_DECODER)
        try:
            template = read_bvh(folder / SKELETON)
            # Every driven joint must exist with three rotation channels, or encoding fails per request.
            for index in select_joints(template.skeleton, manifest["joints"]):
                joint = template.skeleton.joints[index]
                if len(joint.rotation_order) != 3:
                    raise InvalidMotion(f"joint {joint.name} has rotation channels {joint.rotation_order!r}, not three")
        except Exception as exc:  # InvalidMotion or OSError: either way the bundle cannot be served
            raise InvalidBundle(f"{folder / SKELETON} is not a usable skeleton template: {exc}") from exc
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
        return cls(folder, manifest, encoder, decoder, template, text_encoder)

    def speech_features(self, audio: Audio, transcript: Transcript | None) -> SpeechFeatures:
        """Normalised generator inputs for decoded audio and an optional transcript (None → silence)."""
        return self._features(audio, transcript)

    def features_from_frames(self, text: np.ndarray, audio: np.ndarray, duration: float) -> SpeechFeatures:
        """Normalised inputs from raw text and audio frames computed elsewhere (evaluation on a features folder)."""
        return self._features.from_frames(text, audio, duration)

    def encode(self, speech: SpeechFeatures, seed: int) -> np.ndarray:
        """Run the pose-independent speech encoder once: (frames, speech_dim) float32."""
        frames = speech.frames
        feeds = {
            "text": speech.text[None],
            "audio": speech.audio[None],
            "noise": noise_for(seed, frames, self.noise_dim)[None],
        }
        (encoded,) = self._encoder.run(["speech"], feeds)
        return np.ascontiguousarray(encoded[0])

    def generate(self, speech: SpeechFeatures, seed: int) -> Iterator[np.ndarray]:
        """Yield denormalised (pose_dim,) float64 expmap frames one by one, as the loop produces them.

        Lazy: nothing runs until the first frame is asked for, and each later frame is computed
        only when the consumer asks, so a streaming response sends frame t while t+1 is not yet made.
        """
        if speech.frames == 0:
            return
        encoded = self.encode(speech, seed)
        dim = self.pose_dim
        # previous = [p(t-k), ..., p(t-1)] normalised, oldest first, all starting at the mean pose.
        previous = np.tile(self._start, self.previous_poses)[None].copy()  # (1, k*dim) float32
        window = previous[0]
        run = self._decoder.run
        outputs = ["pose"]
        feeds = {"speech": encoded[0:1], "previous": previous}
        for t in range(encoded.shape[0]):
            feeds["speech"] = encoded[t : t + 1]
            pose = run(outputs, feeds)[0][0]  # (dim,) normalised
            # Shift the history left in place and append the new pose (no new arrays per frame).
            window[:-dim] = window[dim:]
            window[-dim:] = pose
            yield pose * self._scale + self._mean

    def generate_all(self, speech: SpeechFeatures, seed: int) -> np.ndarray:
        """The whole rollout as one (frames, pose_dim) float64 array."""
        out = np.empty((speech.frames, self.pose_dim), dtype=np.float64)
        for t, frame in enumerate(self.generate(speech, seed)):
            out[t] = frame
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
