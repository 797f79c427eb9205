"""`python -m exporter train FEATURES --out RUN`: adversarial training of the gesture GAN (paper III.F).

Per batch of segments (L frames with their speech context):
  1. G rolls out the segment with scheduled sampling: encode_speech once, then decode_pose frame by frame,
     feeding back its own pose instead of the true one with probability p (0 → 1 over the first epochs),
     so that it learns to run on its own outputs as it does at inference.
  2. D step:  L_D = mean D(fake) - mean D(real)
  3. G step:  L_G = 1·MSE + 0.6·velocity MSE + 0.3·(-mean D(fake))
Validation is free running from the mean pose (zeros) over whole validation clips with fixed noise,
exactly what the runtime does: no ground-truth pose is ever fed back.

RUN/ gets config.json, stats.json (normalisation, mean pose, joints, fps, text encoder: what the export
needs), skeleton.bvh (the template), log.csv (one row per epoch) and checkpoints/epoch_NNN.pt + last.pt.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from app.inference.generator import correlated, noise_for
from exporter.errors import ExporterError
from exporter.model import (
    GestureDiscriminator,
    GestureGenerator,
    ModelConfig,
    audio_dims,
    check_known_keys,
)
from exporter.training_data import (
    Batch,
    Clip,
    SegmentSampler,
    load_clips,
    read_dataset_json,
)

LOG_COLUMNS = (
    "epoch", "feedback", "mse", "velocity", "wgan", "g_total", "d_loss", "d_real", "d_fake", "gradient_penalty",
    "val_mse", "val_velocity", "val_acceleration", "val_acceleration_true", "frames_per_second", "seconds",
)


@dataclass
class TrainConfig:
    """Every training setting; saved in each checkpoint and in RUN/config.json. Defaults are the paper's,
    except the critic (see ``critic``)."""

    epochs: int = 100
    batch_size: int = 64
    lr: float = 1e-4  # both optimisers (Adam)
    betas: tuple[float, float] = (0.9, 0.999)
    segment_frames: int = 64  # L; the discriminator needs >= 36
    segment_hop: int = 32  # frames between segment starts (overlapping segments)
    w_mse: float = 1.0  # alpha
    w_velocity: float = 0.6  # beta (continuity loss)
    # The adversarial term's weight (the paper's lambda is 0.3, with its sigmoid critic). An unbounded WGAN-GP
    # critic's scores are larger, so 0.01: at 0.3 it outweighed the MSE and made RMSE 27 % worse.
    w_wgan: float = 0.01
    # critic: "wgan-gp" = the WGAN critic as usually made to work (no sigmoid, gradient penalty, several critic
    # steps), the default because it scores better (FGD 22 vs 33 on a held-out corpus; README, Train);
    # "paper" = Table I's discriminator as written (sigmoid output, one step), whose output saturates at 0 for
    # real and generated gestures alike, so its term teaches nothing. The paper's setup: {"critic": "paper",
    # "w_wgan": 0.3}.
    critic: str = "wgan-gp"
    critic_steps: int = 5  # critic updates per generator update (wgan-gp)
    gp_weight: float = 10.0  # gradient penalty weight (wgan-gp, Gulrajani et al. 2017)
    feedback_start: float = 0.0  # scheduled sampling: probability of feeding back G's own pose ...
    feedback_end: float = 1.0  # ... rising linearly to this ...
    feedback_ramp_epochs: int = 50  # ... over this many epochs, then constant
    seed: int = 0
    device: str = "auto"  # auto (CUDA when present) | cpu | cuda
    # naive: nn.GRU over each window (oneDNN's fused GRU; faster to train on CPU, 1462 vs 805 frames/s at
    # batch 64 on 2 cores) | shared: layer-0 projection once per frame (what encode_speech and ONNX run).
    # Same function either way; tests prove it.
    encoder: str = "naive"
    max_batches: int | None = None  # cap per epoch (smoke runs, benchmarks); None = all segments
    val_max_clips: int | None = None  # cap on validation clips; None = all
    keep_checkpoints: int = 5  # epoch checkpoints kept besides last.pt (about 84 MB each); 0 = keep all
    model: ModelConfig = field(default_factory=ModelConfig)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        check_known_keys(cls, data)
        data = dict(data)
        if "model" in data:
            data["model"] = ModelConfig.from_dict(data["model"])
        if "betas" in data:
            data["betas"] = tuple(data["betas"])
        config = cls(**data)
        config.check()
        return config

    def check(self) -> None:
        """ValueError naming the first setting that cannot train (a JSON config holds any value, of any type)."""
        if self.encoder not in ("shared", "naive"):
            raise ValueError(f"encoder must be 'shared' or 'naive', not {self.encoder!r}")
        if self.critic not in CRITICS:
            raise ValueError(f"critic must be one of {', '.join(CRITICS)}, not {self.critic!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, not {self.device!r}")
        for name, low in (("epochs", 1), ("batch_size", 1), ("segment_hop", 1), ("critic_steps", 1),
                          ("feedback_ramp_epochs", 0), ("keep_checkpoints", 0), ("seed", 0),
                          ("segment_frames", GestureDiscriminator.min_frames())):
            value = getattr(self, name)
            if type(value) is not int or value < low:
                raise ValueError(f"{name} must be a whole number of at least {low}, not {value!r}")
        for name in ("max_batches", "val_max_clips"):
            value = getattr(self, name)
            if value is not None and (type(value) is not int or value < 1):
                raise ValueError(f"{name} must be a whole number of at least 1, or null for all, not {value!r}")
        for name in ("lr", "w_mse", "w_velocity", "w_wgan", "gp_weight", "feedback_start", "feedback_end"):
            value = getattr(self, name)
            if type(value) not in (int, float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a number of at least 0, not {value!r}")
        if self.lr <= 0 or not all(type(b) in (int, float) and 0 <= b < 1 for b in self.betas) or len(self.betas) != 2:
            raise ValueError(f"lr must be above 0 and betas two numbers in [0, 1), not {self.lr!r} and {self.betas!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


CRITICS = ("paper", "wgan-gp")


def make_critic(config: TrainConfig) -> GestureDiscriminator:
    return GestureDiscriminator(config.model, sigmoid=config.critic == "paper")


def gradient_penalty(disc: GestureDiscriminator, text: torch.Tensor, audio: torch.Tensor, real: torch.Tensor,
                     fake: torch.Tensor) -> torch.Tensor:
    """E[(‖∇D(x̂)‖ − 1)²] on points between real and generated gestures (the speech is the condition)."""
    eps = torch.rand(real.shape[0], 1, 1, device=real.device)
    mixed = (eps * real + (1 - eps) * fake).requires_grad_(True)
    (grad,) = torch.autograd.grad(disc(text, audio, mixed).sum(), mixed, create_graph=True)
    return ((grad.flatten(1).norm(dim=1) - 1) ** 2).mean()


def feedback_probability(config: TrainConfig, epoch: int) -> float:
    """Scheduled sampling: chance of feeding back G's own pose in (1-based) epoch."""
    ramp = min(1.0, (epoch - 1) / max(1, config.feedback_ramp_epochs))
    return config.feedback_start + (config.feedback_end - config.feedback_start) * ramp


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ExporterError('the training settings ask for device "cuda", but this machine has no CUDA GPU that torch '
                            'can use; set "device": "auto" (or "cpu")')
    return torch.device(name)


def fit_model_config(model: ModelConfig, dataset: dict[str, Any]) -> ModelConfig:
    """The data decides the input widths: text from its encoder, audio from the kind."""
    return replace(model, text_dim=int(dataset["text_encoder"]["dim"]), audio_dim=audio_dims()[model.audio_kind])


# ---------------------------------------------------------------------------------------------------
# One step
# ---------------------------------------------------------------------------------------------------


def segment_speech(batch: Batch, config: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """The segment's own text and audio frames (for D), cut from the context: 2 x (B, L, D)."""
    length = batch.motion.shape[1]
    return batch.text[:, config.past : config.past + length], batch.audio[:, config.past : config.past + length]


def train_step(
    gen: GestureGenerator,
    disc: GestureDiscriminator,
    opt_g: torch.optim.Optimizer,
    opt_d: torch.optim.Optimizer,
    batch: Batch,
    config: TrainConfig,
    feedback: float,
) -> dict[str, float]:
    """The critic's update(s) then one G update on a batch; returns every loss term."""
    mc = gen.config
    real = batch.motion  # (B, L, 45) normalised
    # Padding outside the clip carries no noise, as encode_speech pads text, audio and noise with zeros.
    white = torch.randn(batch.text.shape[:2] + (mc.noise_dim,))
    noise = torch.from_numpy(correlated(white.numpy(), mc.noise_correlation)).to(real.device) * batch.inside
    context = gen.speech_input(batch.text, batch.audio, noise)  # (B, L + 29, input_dim)
    fake = gen(context, batch.previous, real, feedback, naive=config.encoder == "naive")  # (B, L, 45)
    text, audio = segment_speech(batch, mc)

    disc.requires_grad_(True)
    penalty = torch.zeros((), device=real.device)
    for _ in range(config.critic_steps if config.critic == "wgan-gp" else 1):
        d_real = disc(text, audio, real).mean()
        d_fake = disc(text, audio, fake.detach()).mean()
        d_loss = d_fake - d_real
        if config.critic == "wgan-gp":
            penalty = gradient_penalty(disc, text, audio, real, fake.detach())
            d_loss = d_loss + config.gp_weight * penalty
        opt_d.zero_grad(set_to_none=True)
        d_loss.backward()
        opt_d.step()

    disc.requires_grad_(False)  # G's step needs gradients through D, not into it
    mse = F.mse_loss(fake, real)
    velocity = F.mse_loss(fake.diff(dim=1), real.diff(dim=1))  # per-frame speed difference
    wgan = -disc(text, audio, fake).mean()
    g_total = config.w_mse * mse + config.w_velocity * velocity + config.w_wgan * wgan
    opt_g.zero_grad(set_to_none=True)
    g_total.backward()
    opt_g.step()
    disc.requires_grad_(True)
    terms = {"mse": mse, "velocity": velocity, "wgan": wgan, "g_total": g_total,
             "d_loss": d_loss, "d_real": d_real, "d_fake": d_fake, "gradient_penalty": penalty}
    return {k: float(v.detach()) for k, v in terms.items()}


@torch.no_grad()
def validate(gen: GestureGenerator, clips: list[Clip], seed: int, fps: int, device: torch.device) -> dict[str, float]:
    """Free running from the mean pose over whole clips, fixed noise per clip; normalised-pose metrics.

    acceleration: mean |second difference| x fps² (normalised units / s²), with the ground truth's beside it.
    """
    if not clips:
        return {}
    gen.eval()
    sums = {"val_mse": 0.0, "val_velocity": 0.0, "val_acceleration": 0.0, "val_acceleration_true": 0.0}
    frames = 0
    for i, clip in enumerate(clips):
        n = len(clip.motion)
        noise = noise_for([seed, i], n, gen.config.noise_dim, gen.config.noise_correlation)
        inputs = (torch.from_numpy(a)[None].to(device) for a in (clip.text, clip.audio, noise))
        pred = gen.generate(*inputs)[0]  # (T, 45)
        true = torch.from_numpy(clip.motion).to(device)
        sums["val_mse"] += float(F.mse_loss(pred, true, reduction="sum")) / pred.shape[1]
        if n > 2:
            sums["val_velocity"] += float(F.mse_loss(pred.diff(dim=0), true.diff(dim=0), reduction="sum")) / 45
            sums["val_acceleration"] += float(pred.diff(n=2, dim=0).abs().mean(dim=1).sum()) * fps**2
            sums["val_acceleration_true"] += float(true.diff(n=2, dim=0).abs().mean(dim=1).sum()) * fps**2
        frames += n
    gen.train()
    return {k: v / max(1, frames) for k, v in sums.items()}


# ---------------------------------------------------------------------------------------------------
# Run folder, checkpoints, log
# ---------------------------------------------------------------------------------------------------


def write_run_files(out: Path, features: Path, dataset: dict[str, Any], config: TrainConfig) -> None:
    """config.json, stats.json and skeleton.bvh: enough for the export to build a bundle from RUN alone."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps({"train": config.to_dict(), "features": str(features)}, indent=1))
    stats = {
        "fps": dataset["fps"], "joints": dataset["joints"], "text_encoder": dataset["text_encoder"],
        "audio_kind": config.model.audio_kind, "stats": dataset["stats"], "mean_pose": dataset["mean_pose"],
        "splits": {k: len(v) for k, v in dataset["splits"].items()},
        "split_seconds": dataset.get("split_seconds", {}),
    }
    (out / "stats.json").write_text(json.dumps(stats, indent=1))
    if (features / "skeleton.bvh").is_file():
        shutil.copyfile(features / "skeleton.bvh", out / "skeleton.bvh")


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """Write to a temporary name first, so a crash never leaves a half-written checkpoint."""
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def write_log(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)


def seed_epoch(seed: int, epoch: int) -> np.random.Generator:
    """Every epoch's randomness derives from (seed, epoch), so a resumed run repeats it exactly."""
    torch.manual_seed(seed * 1_000_003 + epoch)
    return np.random.default_rng([seed, epoch])


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint written by train(): tensors and plain Python only, so weights_only loading works."""
    return torch.load(path, map_location="cpu", weights_only=True)


def train(
    features: Path, out: Path, config: TrainConfig, resume: bool = False, epochs: int | None = None
) -> list[dict[str, Any]]:
    """Train (or continue) a run up to `epochs` (default config.epochs); returns the log rows of all epochs.

    On resume the checkpoint's configuration is used and `config` is ignored; only `epochs` may extend it.
    """
    checkpoints = out / "checkpoints"
    state = None
    if resume:
        if not (checkpoints / "last.pt").is_file():
            raise ExporterError(f"--resume: no checkpoint at {checkpoints / 'last.pt'}")
        state = load_checkpoint(checkpoints / "last.pt")
        saved = dict(state["train_config"])
        saved["model"] = ModelConfig.from_saved(saved["model"]).to_dict()  # runs from before the noise setting
        config = TrainConfig.from_dict(saved)
    elif (checkpoints / "last.pt").is_file():  # starting over would mix this run's checkpoints with the old one's
        raise ExporterError(f"{out} already holds a run ({checkpoints / 'last.pt'}); pass --resume to continue it, "
                            "or give a new --out for a new run.")
    if epochs is not None:
        if resume and epochs <= int(state["epoch"]):
            raise ExporterError(f"--resume --epochs {epochs}: the run has trained {state['epoch']} epochs already; "
                                f"give the total to reach, more than {state['epoch']}.")
        config = replace(config, epochs=epochs)
    try:
        config.check()
    except ValueError as exc:
        raise ExporterError(f"{'--epochs' if 'epochs must' in str(exc) else 'the training settings'}: {exc}") from exc
    dataset = read_dataset_json(features)
    config = replace(config, model=fit_model_config(config.model, dataset))
    device = pick_device(config.device)
    torch.manual_seed(config.seed)  # initial weights
    gen, disc = GestureGenerator(config.model).to(device), make_critic(config).to(device)
    opt_g = torch.optim.Adam(gen.parameters(), lr=config.lr, betas=config.betas)
    opt_d = torch.optim.Adam(disc.parameters(), lr=config.lr, betas=config.betas)
    start = 1
    if state is not None:
        gen.load_state_dict(state["generator"])
        disc.load_state_dict(state["discriminator"])
        opt_g.load_state_dict(state["optimizer_g"])
        opt_d.load_state_dict(state["optimizer_d"])
        start = state["epoch"] + 1  # seed_epoch re-derives every random stream: no RNG state to restore
    write_run_files(out, features, dataset, config)
    checkpoints.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = list(state["log"]) if state is not None else []

    mc = config.model
    sampler = SegmentSampler(load_clips(features, dataset, "train", mc.audio_kind), mc,
                             config.segment_frames, config.segment_hop)
    if not len(sampler):
        raise ExporterError(f"no training clip of {config.segment_frames} frames or more in {features}")
    val_clips = load_clips(features, dataset, "validation", mc.audio_kind)[: config.val_max_clips]
    gen.train()
    disc.train()
    for epoch in range(start, config.epochs + 1):
        rng = seed_epoch(config.seed, epoch)
        p = feedback_probability(config, epoch)
        groups = sampler.batches(config.batch_size, rng, config.max_batches)
        sums: dict[str, float] = {}
        frames, began = 0, time.perf_counter()
        bar = tqdm(groups, desc=f"epoch {epoch}/{config.epochs}", unit="batch", disable=None, leave=False)
        for ids in bar:
            batch = sampler.batch(ids).to(device)
            terms = train_step(gen, disc, opt_g, opt_d, batch, config, p)
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v * len(ids)
            frames += len(ids) * config.segment_frames
            bar.set_postfix(g=f"{terms['g_total']:.4f}", d=f"{terms['d_loss']:.4f}")
        seconds = time.perf_counter() - began
        row: dict[str, Any] = {"epoch": epoch, "feedback": round(p, 6)}
        row |= {k: v / max(1, frames // config.segment_frames) for k, v in sums.items()}
        row |= validate(gen, val_clips, config.seed, int(dataset["fps"]), device)
        row |= {"frames_per_second": round(frames / seconds, 1), "seconds": round(seconds, 3)}
        rows.append(row)
        state = {
            "epoch": epoch, "generator": gen.state_dict(), "discriminator": disc.state_dict(),
            "optimizer_g": opt_g.state_dict(), "optimizer_d": opt_d.state_dict(),
            "model_config": mc.to_dict(), "train_config": config.to_dict(), "log": rows,
        }
        save_checkpoint(checkpoints / f"epoch_{epoch:03d}.pt", state)
        shutil.copyfile(checkpoints / f"epoch_{epoch:03d}.pt", checkpoints / "last.pt")
        if config.keep_checkpoints and epoch > config.keep_checkpoints:
            (checkpoints / f"epoch_{epoch - config.keep_checkpoints:03d}.pt").unlink(missing_ok=True)
        write_log(out / "log.csv", rows)
        val = f", val mse {row['val_mse']:.4f}" if "val_mse" in row else ""
        tqdm.write(f"epoch {epoch}: g {row.get('g_total', 0):.4f} d {row.get('d_loss', 0):.4f}{val}, "
                   f"{row['frames_per_second']:.0f} frames/s")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("features", type=Path, help="features folder written by `python -m exporter dataset`")
    parser.add_argument("--out", type=Path, required=True, help="run folder (checkpoints, log, config)")
    parser.add_argument("--epochs", type=int, help="epochs in total (default 100; with --resume: train up to this)")
    parser.add_argument("--config", help="TrainConfig as JSON, inline or a file: '{\"batch_size\": 16}' or config.json")
    parser.add_argument("--seed", type=int, help="seed of weights, batches, noise and sampling (default 0)")
    parser.add_argument("--resume", action="store_true", help="continue from RUN/checkpoints/last.pt")


def read_config(given: str) -> TrainConfig:
    """--config: JSON written on the command line (it starts with a brace) or the path of a JSON file."""
    try:
        text = given if given.lstrip().startswith("{") else Path(given).read_text(encoding="utf-8")
        return TrainConfig.from_dict(json.loads(text))
    except OSError as exc:
        raise ExporterError(f"--config {given!r}: {exc.strerror}; give a JSON file or the JSON itself, "
                            "e.g. '{\"batch_size\": 16}'.") from exc
    except json.JSONDecodeError as exc:
        raise ExporterError(f"--config is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}.") from exc
    except (TypeError, ValueError) as exc:  # unknown keys, wrong values: the message names them
        raise ExporterError(f"--config: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    if args.resume and (args.config or args.seed is not None):  # the checkpoint's own settings continue
        raise ExporterError("--resume continues the run with its own settings; --config and --seed cannot change "
                            "them (start a new run with a new --out for that).")
    config = read_config(args.config) if args.config else TrainConfig()
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    rows = train(args.features, args.out, config, resume=args.resume, epochs=args.epochs)
    print(f"trained {len(rows)} epochs; run folder {args.out}")
    return 0
