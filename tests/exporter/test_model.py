"""GestureGenerator / GestureDiscriminator: shapes of every ablation, the shared-projection GRU, FiLM."""

from __future__ import annotations

import pytest
import torch

from exporter.model import GestureDiscriminator, GestureGenerator, ModelConfig, SPEECH_DIM

TINY = {"text_dim": 8, "gru_hidden": 8}
ABLATIONS = [
    {},
    {"use_text": False},
    {"use_audio": False},
    {"use_gru": False},
    {"use_film": False},
    *({"audio_kind": kind} for kind in ("mel", "prosody", "mfcc+prosody", "mel+prosody")),
]


def config(**overrides: object) -> ModelConfig:
    kind = str(overrides.pop("audio_kind", "mfcc"))
    return ModelConfig.for_audio(kind, **{**TINY, **overrides})


def speech(c: ModelConfig, batch: int = 2, frames: int = 7) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return tuple(torch.randn(batch, frames, d, generator=g) for d in (c.text_dim, c.audio_dim, c.noise_dim))


@pytest.mark.parametrize("overrides", ABLATIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "full")
def test_generator_shapes_every_ablation(overrides: dict) -> None:
    c = config(**overrides)
    gen = GestureGenerator(c).eval()
    code = gen.encode_speech(*speech(c))
    assert code.shape == (2, 7, SPEECH_DIM)
    pose = gen.decode_pose(code[:, 0], torch.zeros(2, c.previous_poses * c.pose_dim))
    assert pose.shape == (2, c.pose_dim) and pose.abs().max() < 1
    context = torch.randn(3, 5 + c.window - 1, c.input_dim)
    assert gen(context, torch.zeros(3, 135), torch.zeros(3, 5, 45), feedback=0.5).shape == (3, 5, 45)
    assert gen.generate(*speech(c)).shape == (2, 7, 45)


@pytest.mark.parametrize("overrides", ABLATIONS, ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()) or "full")
def test_discriminator_shape_every_ablation(overrides: dict) -> None:
    c = config(**overrides)
    disc = GestureDiscriminator(c)
    text, audio, _ = speech(c, batch=3, frames=64)
    out = disc(text, audio, torch.randn(3, 64, 45))
    assert out.shape == (3,) and ((out > 0) & (out < 1)).all()


def test_discriminator_min_frames_is_the_conv_stack_receptive_field() -> None:
    c = config()
    disc = GestureDiscriminator(c)
    n = disc.min_frames()
    assert n == 36
    text, audio, _ = speech(c, batch=1, frames=n)
    assert disc(text, audio, torch.randn(1, n, 45)).shape == (1,)
    with pytest.raises(RuntimeError):
        disc(text[:, :-1], audio[:, :-1], torch.randn(1, n - 1, 45))


def test_generator_paper_widths() -> None:
    c = ModelConfig(text_dim=768)
    gen = GestureGenerator(c)
    assert c.input_dim == 814 and gen.gru.input_size == 814
    assert gen.project.in_features == 3840 and gen.film.in_features == 135 and gen.out.in_features == 256
    assert {n for n, _ in gen.gru.named_parameters()} >= {"weight_ih_l0", "weight_hh_l1_reverse", "bias_ih_l0_reverse"}


@pytest.mark.parametrize("use_gru", [True, False])
def test_encode_speech_equals_naive_per_window(use_gru: bool) -> None:
    c = config(use_gru=use_gru)
    torch.manual_seed(0)
    gen = GestureGenerator(c).eval()
    for frames in (1, 5, 40):  # shorter than, and longer than, one window
        inputs = speech(c, frames=frames)
        torch.testing.assert_close(gen.encode_speech(*inputs), gen.encode_speech_naive(*inputs), atol=1e-5, rtol=1e-5)


def test_encode_speech_window_sees_past_and_future_only() -> None:
    """Frame t depends on frames t-past .. t+future-1 and nothing else."""
    c = config()
    torch.manual_seed(0)
    gen = GestureGenerator(c).eval()
    text, audio, noise = speech(c, batch=1, frames=60)
    base = gen.encode_speech(text, audio, noise)
    t = 30
    for frame, changes in ((t - c.past, True), (t + c.future - 1, True), (t - c.past - 1, False), (t + c.future, False)):
        poked = audio.clone()
        poked[0, frame] += 5.0
        moved = (gen.encode_speech(text, poked, noise)[0, t] - base[0, t]).abs().max() > 1e-6
        assert bool(moved) is changes, frame


def test_encode_speech_ignores_ablated_inputs() -> None:
    c = config(use_text=False)
    gen = GestureGenerator(c).eval()
    text, audio, noise = speech(c)
    torch.testing.assert_close(gen.encode_speech(text, audio, noise), gen.encode_speech(text * 0 + 9, audio, noise))


def test_encode_speech_matches_naive_gradients_in_training() -> None:
    c = config(dropout=0.0)
    torch.manual_seed(0)
    gen = GestureGenerator(c).train()
    inputs = speech(c, frames=9)
    gen.encode_speech(*inputs).square().sum().backward()
    shared = {n: p.grad.clone() for n, p in gen.named_parameters() if p.grad is not None}
    gen.zero_grad()
    gen.encode_speech_naive(*inputs).square().sum().backward()
    for name, grad in shared.items():
        torch.testing.assert_close(grad, gen.get_parameter(name).grad, atol=1e-4, rtol=1e-4)


def test_decode_pose_film_identity_when_gamma_beta_zero() -> None:
    c = config()
    gen = GestureGenerator(c).eval()
    torch.nn.init.zeros_(gen.film.weight)
    torch.nn.init.zeros_(gen.film.bias)
    code = torch.randn(4, SPEECH_DIM)
    previous = torch.randn(4, 135)
    torch.testing.assert_close(gen.decode_pose(code, previous), torch.tanh(gen.out(code)))


def test_decode_pose_without_film_ignores_previous() -> None:
    gen = GestureGenerator(config(use_film=False)).eval()
    code = torch.randn(4, SPEECH_DIM)
    torch.testing.assert_close(gen.decode_pose(code, torch.zeros(4, 135)), gen.decode_pose(code, torch.randn(4, 135)))


def test_forward_teacher_forced_equals_frame_by_frame_decoding() -> None:
    """feedback=0 feeds the true poses: each frame is decode_pose of the true previous three."""
    c = config()
    torch.manual_seed(0)
    gen = GestureGenerator(c).eval()
    frames = 6
    context = torch.randn(1, frames + c.window - 1, c.input_dim)
    previous, target = torch.randn(1, 135), torch.randn(1, frames, 45)
    out = gen(context, previous, target, feedback=0.0)
    code = gen.encode_context(context)
    history = torch.cat((previous.view(1, 3, 45), target), dim=1)
    for t in range(frames):
        expected = gen.decode_pose(code[:, t], history[:, t : t + 3].reshape(1, 135))
        torch.testing.assert_close(out[:, t], expected)


def test_model_config_rejects_mismatched_audio_dim() -> None:
    with pytest.raises(ValueError, match="for_audio"):
        ModelConfig(audio_kind="mel")
    assert ModelConfig.from_dict({"audio_kind": "mel"}).audio_dim == 64
    with pytest.raises(ValueError, match="unknown"):
        ModelConfig.from_dict({"use_txt": False})
