"""The speech-to-gesture GAN of the paper (Section III.D-E): generator and discriminator.

Read top to bottom: ModelConfig → the GRU recurrence → GestureGenerator (encode_speech, decode_pose,
forward) → GestureDiscriminator. All tensors are float32; every feature is normalised ((x - mean) / std,
motion (p - mean) / scale), so a zero frame is the mean frame. That is why edges are padded with zeros.

Time layout. Frame t of the output sees the speech window of `past + future` = 30 frames
t-past .. t+future-1 (10 past frames, the current frame, 19 following: Gesticulator's convention and the
paper's 30 × 128 = 3840 flatten). Frames outside the clip are zeros.

Split for fast autoregression (what the ONNX export uses):
  encode_speech(text, audio, noise) -> speech (B, T, 256)  pose-independent, run once per clip
  decode_pose(speech_t, previous)   -> pose (B, 45)        FiLM + output layer, run frame by frame
`previous` is the last `previous_poses` normalised poses, oldest first: [p_{t-3}, p_{t-2}, p_{t-1}].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from app.speech.acoustic import AUDIO_FEATURES

# Widths from the paper's tables; fixed because the ONNX graphs and the runtime rely on them.
SPEECH_DIM = 256  # encode_speech output per frame (Linear 512->256)
PROJECT_DIM = 512  # Linear 3840->512
D_EMBED = (32, 64)  # discriminator per-modality embedding: Linear d->32, LeakyReLU, Linear 32->64
D_CONVS = (  # (kernel, stride, out channels) of the discriminator's six Conv1d layers, padding 0
    (3, 1, 192),
    (4, 2, 256),
    (3, 1, 256),
    (4, 2, 512),
    (3, 1, 512),
    (4, 2, 1024),
)
D_HEAD = (512, 256)  # Linear 1024->512->256->1
LEAKY_SLOPE = 0.2

def audio_dims() -> dict[str, int]:
    """Audio feature kind -> width: the serving side's table, so the model and the features cannot drift."""
    return dict(AUDIO_FEATURES)


def check_known_keys(config_class: type, data: dict[str, Any]) -> None:
    """A configuration read from JSON names only fields of its dataclass; a typo must not be silently ignored."""
    known = {f.name for f in fields(config_class)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"unknown {config_class.__name__} keys {sorted(unknown)}; known: {sorted(known)}")


@dataclass
class ModelConfig:
    """Everything that shapes the networks; every ablation of the paper is a setting here."""

    text_dim: int = 384  # 384 for all-MiniLM-L6-v2; 768 (BERT) gives the paper's 814-wide GRU input
    audio_kind: str = "mfcc"  # mfcc | mel | prosody | mfcc+prosody | mel+prosody
    audio_dim: int = 26  # must match audio_kind (use ModelConfig.for_audio(kind) to set both)
    noise_dim: int = 20
    # AR(1) correlation of the noise from frame to frame (app.inference.generator.correlated); 0 = white.
    noise_correlation: float = 0.9
    past: int = 10  # speech frames before the current one in each window
    future: int = 20  # the current frame and the 19 after it
    previous_poses: int = 3  # poses fed back to FiLM
    pose_dim: int = 45  # 15 joints x 3 expmap values
    gru_hidden: int = 64  # per direction; 128 per frame out of the bi-GRU
    gru_layers: int = 2
    dropout: float = 0.2  # between GRU layers (nn.GRU semantics)
    use_text: bool = True
    use_audio: bool = True
    use_gru: bool = True  # False: a per-frame Linear of the same output width replaces the GRU
    use_film: bool = True  # False: previous poses are ignored

    def __post_init__(self) -> None:
        dims = audio_dims()
        if self.audio_kind not in dims:
            raise ValueError(f"audio_kind {self.audio_kind!r} unknown; choose one of {sorted(dims)}")
        if self.audio_dim != dims[self.audio_kind]:
            raise ValueError(
                f"audio_dim {self.audio_dim} does not match audio_kind {self.audio_kind!r} "
                f"({dims[self.audio_kind]}); build the config with ModelConfig.for_audio(kind)"
            )
        if not (self.use_text or self.use_audio):
            # Noise alone carries no speech; the paper never trains that and neither do we.
            raise ValueError("at least one of use_text and use_audio must be True")

    @classmethod
    def for_audio(cls, audio_kind: str, **kwargs: Any) -> ModelConfig:
        """A config whose audio_dim follows the audio kind."""
        return cls(audio_kind=audio_kind, audio_dim=audio_dims()[audio_kind], **kwargs)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """From JSON; unknown keys are an error so a typo is not silently ignored."""
        check_known_keys(cls, data)
        if "audio_kind" in data and data["audio_kind"] not in audio_dims():
            raise ValueError(f"audio_kind {data['audio_kind']!r} unknown; choose one of {sorted(audio_dims())}")
        if "audio_kind" in data and "audio_dim" not in data:
            data = {**data, "audio_dim": audio_dims()[data["audio_kind"]]}
        return cls(**data)

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> ModelConfig:
        """From a checkpoint or a bundle: those written before ``noise_correlation`` existed had white noise."""
        return cls.from_dict({"noise_correlation": 0.0} | dict(data))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def window(self) -> int:
        """Speech frames seen by one output frame (30)."""
        return self.past + self.future

    @property
    def input_dim(self) -> int:
        """Width of one speech frame entering the GRU: [text ⊕ audio ⊕ noise] (814 for BERT + MFCC)."""
        return self.text_dim * self.use_text + self.audio_dim * self.use_audio + self.noise_dim

    @property
    def frame_dim(self) -> int:
        """Width of one encoded window position (128 = 2 directions x 64)."""
        return 2 * self.gru_hidden


# ---------------------------------------------------------------------------------------------------
# GRU recurrence from precomputed input gates (nn.GRU's equations and parameter layout).
#   r = σ(W_ir x + b_ir + W_hr h + b_hr)   z = σ(W_iz x + b_iz + W_hz h + b_hz)
#   n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))   h' = (1 - z) ⊙ n + z ⊙ h
# Both directions run in one batched step: direction 0 walks window positions 0 → S-1, direction 1
# walks S-1 → 0, so step s of the pair reads position s and S-1-s. Half the steps and few, large ONNX
# nodes. The r, z gates and the n gate are kept in separate tensors from the input projection on, so no
# step slices a gate tensor apart (ONNX Runtime copies every slice), and every bias that can be is added
# once with the input projection.
# ---------------------------------------------------------------------------------------------------


@dataclass
class LayerWeights:
    """One GRU layer's parameters for both directions (leading axis 2), laid out for gru_steps."""

    w_rz: torch.Tensor  # (2, D, 2H) transposed input weights of r and z
    w_n: torch.Tensor  # (2, D, H) of n
    b_rz: torch.Tensor  # (2, 1, 2H): b_i + b_h of r and z, added with the input projection
    b_in: torch.Tensor  # (2, 1, H): only b_in joins the input projection; b_hn sits inside r ⊙ (.)
    u_rz: torch.Tensor  # (2, H, 2H) transposed recurrent weights of r and z
    u_n: torch.Tensor  # (2, H, H) of n
    b_hn: torch.Tensor  # (2, 1, H)

    @classmethod
    def of(cls, gru: nn.GRU, layer: int) -> LayerWeights:
        """nn.GRU's layer `layer` of both directions, split by gate and transposed for x @ W."""
        w_ih, w_hh = (direction_params(gru, name, layer).transpose(1, 2) for name in ("weight_ih", "weight_hh"))
        b_ih, b_hh = (direction_params(gru, name, layer).unsqueeze(1) for name in ("bias_ih", "bias_hh"))
        rz = 2 * gru.hidden_size
        return cls(w_ih[..., :rz], w_ih[..., rz:], b_ih[..., :rz] + b_hh[..., :rz], b_ih[..., rz:],
                   w_hh[..., :rz], w_hh[..., rz:], b_hh[..., rz:])


def gru_steps(gates_rz: torch.Tensor, gates_n: torch.Tensor, weights: LayerWeights) -> torch.Tensor:
    """Both directions of one GRU layer over every window.

    gates_rz: (S, 2, N, 2H) and gates_n: (S, 2, N, H), the input gates of step s with their biases
    (LayerWeights.b_rz, b_in) for N windows. Returns the states (S, 2, N, H) in step order.
    """
    size = weights.u_n.shape[1]
    h = gates_n.new_zeros(gates_n.shape[1:])  # (2, N, H): every window starts at 0
    states = []
    for step in range(gates_rz.shape[0]):
        rz = torch.sigmoid(gates_rz[step] + torch.matmul(h, weights.u_rz))  # r and z in one op
        r, z = rz.split(size, dim=-1)
        n = torch.tanh(gates_n[step] + r * (torch.matmul(h, weights.u_n) + weights.b_hn))
        h = n + z * (h - n)  # = (1 - z) n + z h; torch.lerp exports as a slow Where
        states.append(h)
    return torch.stack(states)


def own_first(w: torch.Tensor) -> torch.Tensor:
    """Input weights (2, 2H, G) of a deeper layer, whose input is [forward ⊕ reverse], reordered so each
    direction reads [own ⊕ other] (the reverse direction's rows swapped in halves)."""
    other = w[1].reshape(2, -1, w.shape[-1]).flip(0).reshape(-1, w.shape[-1])
    return torch.stack((w[0], other))


def direction_params(gru: nn.GRU, name: str, layer: int) -> torch.Tensor:
    """nn.GRU's parameter `name` of one layer for both directions, stacked: (2, ...)."""
    return torch.stack([getattr(gru, f"{name}_l{layer}{tag}") for tag in ("", "_reverse")])


class GestureGenerator(nn.Module):
    """G: speech windows (+ noise) → 256-d speech code per frame → FiLM on previous poses → pose (45)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        if c.use_gru:
            # A real nn.GRU holds the weights (standard names, loadable anywhere); encode_speech runs its
            # recurrence itself so layer 0's input projection is computed once per frame, not per window.
            self.gru = nn.GRU(
                c.input_dim, c.gru_hidden, num_layers=c.gru_layers, bidirectional=True,
                dropout=c.dropout if c.gru_layers > 1 else 0.0, batch_first=True,
            )
        else:
            self.frame_encoder = nn.Linear(c.input_dim, c.frame_dim)  # per-frame, same width as the bi-GRU
        self.project = nn.Linear(c.window * c.frame_dim, PROJECT_DIM)  # 3840 -> 512, tanh
        self.reduce = nn.Linear(PROJECT_DIM, SPEECH_DIM)  # 512 -> 256
        if c.use_film:
            self.film = nn.Linear(c.previous_poses * c.pose_dim, 2 * SPEECH_DIM)  # 135 -> 512 = γ, β
        self.out = nn.Linear(SPEECH_DIM, c.pose_dim)  # 256 -> 45, tanh

    # -- speech side -----------------------------------------------------------------------------------

    def speech_input(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """[text ⊕ audio ⊕ noise] per frame, ablated modalities left out: (B, T, input_dim)."""
        parts = ([text] if self.config.use_text else []) + ([audio] if self.config.use_audio else [])
        return torch.cat(parts + [noise], dim=-1)

    def pad(self, x: torch.Tensor) -> torch.Tensor:
        """Zero frames (= the mean) before and after: (B, T, D) -> (B, past + T + future - 1, D)."""
        return F.pad(x, (0, 0, self.config.past, self.config.future - 1))

    def encode_speech(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Pose-independent speech code: text (B,T,Dt), audio (B,T,Da), noise (B,T,noise) -> (B,T,256).

        Ablated inputs are accepted and ignored, so the signature (and the ONNX graph's inputs) never change.
        """
        return self.encode_context(self.pad(self.speech_input(text, audio, noise)))

    def encode_context(self, x: torch.Tensor) -> torch.Tensor:
        """Speech code of the frames that have full context in x: (B, T + window - 1, D) -> (B, T, 256).

        Training feeds real neighbouring frames here instead of zero padding.
        """
        c = self.config
        frames = x.shape[1] - c.window + 1
        batch = x.shape[0]
        if c.use_gru:
            positions = self._bigru_shared(x, frames)  # (30, B*T, 128)
            flat = positions.transpose(0, 1).reshape(batch, frames, -1)  # (B, T, 30 * 128), position-major
        else:
            y = self.frame_encoder(x)  # (B, T + 29, 128) once per frame, then windows are slices
            flat = torch.cat([y[:, k : k + frames] for k in range(c.window)], dim=-1)
        return self.reduce(torch.tanh(self.project(flat)))

    def _bigru_shared(self, x: torch.Tensor, frames: int) -> torch.Tensor:
        """Bi-GRU over every window of x (B, T + S - 1, D): the layer output per position, (S, B*T, 2H).

        Step s pairs the forward direction at window position s with the reverse one at S-1-s, and the
        gates of all windows of a step are two tensors, (2, B*T, 2H) for r and z and (2, B*T, H) for n.
        """
        gru, c = self.gru, self.config
        steps, batch, length = c.window, x.shape[0], x.shape[1]
        device = x.device
        # Layer 0: W_ih x of a frame is the same in all 30 windows that contain it: project every frame once,
        # then one gather lays the windows out by step: window t at step s reads frame t + s (reverse: t + S-1-s).
        step = torch.arange(steps, device=device)
        start = torch.stack((step, steps - 1 - step), dim=1)  # (S, 2): first frame read at each step
        frame = (
            torch.arange(batch, device=device)[:, None] * (2 * length)  # (B, 1)
            + torch.arange(frames, device=device)[None]  # (1, T)
        )
        index = start[:, :, None, None] + torch.arange(2, device=device)[:, None, None] * length + frame  # (S, 2, B, T)

        def by_step(projected: torch.Tensor) -> torch.Tensor:  # (B, 2, L, G) per frame -> (S, 2, B*T, G)
            return projected.reshape(batch * 2 * length, -1)[index].reshape(steps, 2, batch * frames, -1)

        weights = LayerWeights.of(gru, 0)
        states = gru_steps(by_step(torch.matmul(x.unsqueeze(1), weights.w_rz) + weights.b_rz.unsqueeze(0)),
                           by_step(torch.matmul(x.unsqueeze(1), weights.w_n) + weights.b_in.unsqueeze(0)), weights)
        for layer in range(1, c.gru_layers):
            # Deeper layers see window-specific states. Step s of direction d needs the previous layer's
            # output at its position: forward states of step s with reverse states of step S-1-s, and
            # the mirror for the reverse direction, i.e. [states ⊕ states flipped in step and direction].
            inputs = torch.cat((states, states.flip((0, 1))), dim=-1)  # (S, 2, N, 2H)
            inputs = F.dropout(inputs, gru.dropout, self.training)
            weights = LayerWeights.of(gru, layer)  # input [own ⊕ other]: the reverse reads [reverse ⊕ forward]
            states = gru_steps(torch.matmul(inputs, own_first(weights.w_rz)) + weights.b_rz,
                               torch.matmul(inputs, own_first(weights.w_n)) + weights.b_in, weights)  # (S, 2, N, H)
        # Window position k: forward state of step k ⊕ reverse state of step S-1-k.
        return torch.cat((states[:, 0], states[:, 1].flip(0)), dim=-1)

    def encode_context_naive(self, x: torch.Tensor) -> torch.Tensor:
        """Reference: nn.GRU over each unfolded window (what the paper's model literally computes)."""
        c = self.config
        b, n, d = x.shape
        frames = n - c.window + 1
        windows = x.unfold(1, c.window, 1).permute(0, 1, 3, 2)  # (B, T, 30, D)
        windows = windows.reshape(b * frames, c.window, d)
        if c.use_gru:
            y, _ = self.gru(windows)  # (B*T, 30, 128)
        else:
            y = self.frame_encoder(windows)
        flat = y.reshape(b, frames, c.window * c.frame_dim)
        return self.reduce(torch.tanh(self.project(flat)))

    def encode_speech_naive(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """encode_speech computed the naive way; equal to it up to float rounding (tests prove it)."""
        return self.encode_context_naive(self.pad(self.speech_input(text, audio, noise)))

    # -- pose side -------------------------------------------------------------------------------------

    def decode_pose(self, speech: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        """speech (B, 256), previous (B, previous_poses * 45) normalised, oldest first -> pose (B, 45).

        FiLM: h · (1 + γ) + β with γ, β from the previous poses, so zero γ, β leave h unchanged.
        """
        h = speech
        if self.config.use_film:
            gamma, beta = self.film(previous).chunk(2, dim=-1)  # 2 x (B, 256)
            h = h * (1.0 + gamma) + beta
        return torch.tanh(self.out(h))

    def forward(
        self,
        context: torch.Tensor,
        previous: torch.Tensor,
        target: torch.Tensor | None = None,
        feedback: float = 1.0,
        naive: bool = False,
    ) -> torch.Tensor:
        """Training rollout with scheduled sampling over one segment.

        context: (B, L + window - 1, input_dim) speech input with its real neighbours (see speech_input);
        previous: (B, previous_poses * 45) poses before the segment; target: (B, L, 45) ground truth.
        After each frame, per sample, the next `previous` gets the model's own (detached) pose with
        probability `feedback`, else the true pose (feedback = 1 or target None: free running).
        naive: use the reference nn.GRU-per-window encoder (same result, slower; for benchmarks).
        Returns poses (B, L, 45).
        """
        encode = self.encode_context_naive if naive else self.encode_context
        speech = encode(context)  # (B, L, 256), once per segment
        poses = []
        for t in range(speech.shape[1]):
            pose = self.decode_pose(speech[:, t], previous)  # (B, 45)
            poses.append(pose)
            fed = pose.detach()
            if target is not None and feedback < 1.0:
                own = torch.rand(pose.shape[0], 1, device=pose.device) < feedback
                fed = torch.where(own, fed, target[:, t])
            previous = torch.cat((previous[:, self.config.pose_dim :], fed), dim=-1)
        return torch.stack(poses, dim=1)

    @torch.no_grad()
    def generate(self, text: torch.Tensor, audio: torch.Tensor, noise: torch.Tensor, naive: bool = False) -> torch.Tensor:
        """Inference as the runtime does it: free running from the mean pose (zeros). -> (B, T, 45).

        naive: the reference nn.GRU-per-window encoder (same result, slower; for benchmarks).
        """
        speech = (self.encode_speech_naive if naive else self.encode_speech)(text, audio, noise)
        b = speech.shape[0]
        previous = speech.new_zeros(b, self.config.previous_poses * self.config.pose_dim)
        poses = []
        for t in range(speech.shape[1]):
            pose = self.decode_pose(speech[:, t], previous)
            poses.append(pose)
            previous = torch.cat((previous[:, self.config.pose_dim :], pose), dim=-1)
        return torch.stack(poses, dim=1)


class GestureDiscriminator(nn.Module):
    """D(text, audio, gestures) -> (B,): are these gestures real and matched to the speech?

    ``sigmoid=True`` is the paper's Table I (a probability in (0, 1), used in a WGAN loss as written);
    ``sigmoid=False`` is the WGAN critic as it is usually made to work (an unbounded score, trained with a
    gradient penalty): a sigmoid saturates, so the critic's gradients vanish and the adversarial term stops
    teaching the generator anything.
    """

    def __init__(self, config: ModelConfig, sigmoid: bool = True) -> None:
        super().__init__()
        self.config = config
        self.sigmoid = sigmoid
        c = config

        def embed(dim: int) -> nn.Sequential:
            return nn.Sequential(
                nn.Linear(dim, D_EMBED[0]), nn.LeakyReLU(LEAKY_SLOPE), nn.Linear(D_EMBED[0], D_EMBED[1])
            )

        self.embed_text = embed(c.text_dim) if c.use_text else None
        self.embed_audio = embed(c.audio_dim) if c.use_audio else None
        self.embed_pose = embed(c.pose_dim)
        channels = D_EMBED[1] * (1 + c.use_text + c.use_audio)  # 192 with all modalities
        self.convs = nn.ModuleList()
        self.norms = nn.ModuleList()
        for i, (kernel, stride, out_ch) in enumerate(D_CONVS):
            self.convs.append(nn.Conv1d(channels, out_ch, kernel, stride))
            if i < len(D_CONVS) - 1:  # five Conv + LeakyReLU + LayerNorm blocks, then a bare Conv1d
                self.norms.append(nn.LayerNorm(out_ch))
            channels = out_ch
        self.head = nn.Sequential(
            nn.Linear(channels, D_HEAD[0]), nn.LeakyReLU(LEAKY_SLOPE),
            nn.Linear(D_HEAD[0], D_HEAD[1]), nn.LeakyReLU(LEAKY_SLOPE),
            nn.Linear(D_HEAD[1], 1),
        )

    @staticmethod
    def min_frames() -> int:
        """Shortest segment the conv stack accepts (36 frames); longer ones are pooled over time."""
        n = 1
        for kernel, stride, _ in reversed(D_CONVS):
            n = (n - 1) * stride + kernel
        return n

    def forward(self, text: torch.Tensor, audio: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """text (B,L,Dt), audio (B,L,Da), poses (B,L,45), L >= min_frames() -> (B,) probabilities."""
        parts = [self.embed_text(text)] if self.embed_text is not None else []
        parts += [self.embed_audio(audio)] if self.embed_audio is not None else []
        parts.append(self.embed_pose(poses))
        x = torch.cat(parts, dim=-1).transpose(1, 2)  # (B, 192, L): channels for Conv1d
        for i, conv in enumerate(self.convs):
            x = conv(x)
            if i < len(self.norms):
                x = F.leaky_relu(x, LEAKY_SLOPE)
                x = self.norms[i](x.transpose(1, 2)).transpose(1, 2)  # LayerNorm over channels per step
        # For L = 64 the stack leaves 4 steps of 1024 channels (the table's 1024 assumes 1): average
        # them so any segment length >= 36 gives one 1024-d vector.
        x = x.mean(dim=2)  # (B, 1024)
        score = self.head(x).squeeze(-1)
        return torch.sigmoid(score) if self.sigmoid else score
