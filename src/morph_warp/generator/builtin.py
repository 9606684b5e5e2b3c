"""The built-in text-conditioned motion generator: a small diffusion model (``generator.model``) over
the joint features of ``generator.features``, with the normalisation of its pretraining set.

Samples are joint-only Motions, like MDM's and MoMask's output: joints (F, 22, 3) float32, world
Z-up metres, floor z = 0, at the model's fps (20 by default), starting over the origin facing -Y,
with ``condition`` the text they were generated for. No rotations: the refiner retargets them.

File (``save``/``load``): one ``torch.save`` dict read back with ``torch.load(weights_only=True)``:
``format`` ("morph-warp-generator"), ``format_version`` (1), ``model_config`` (``ModelConfig`` as a
dict), ``state_dict`` (the network's tensors), ``feature_mean``/``feature_std`` ((67,) float32
tensors), ``history`` (list of dicts: how it was trained and fine-tuned), ``versions``. Written to a
temporary file beside the target and renamed over it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from morph_warp.errors import InputError
from morph_warp.generator.features import FEATURE_DIM, decode, encode
from morph_warp.generator.model import Denoiser, Diffusion, ModelConfig
from morph_warp.generator.text import token_ids

FORMAT = "morph-warp-generator"
FORMAT_VERSION = 1
# a feature column whose pretraining std is below this is scaled by this instead (no blow-up of near-constants)
MIN_STD = 1e-3


def motion_window(motion, frames: int, fps: float) -> np.ndarray:
    """Features (frames, 67) float32 of a Motion at the generator's rate: resampled to ``fps`` when its
    rate differs (duration kept), then its first ``frames`` frames, a shorter clip holding its last frame."""
    from morph_warp.motion.resample import resample

    m = resample(motion, fps) if abs(motion.fps - fps) > 1e-9 else motion
    idx = np.minimum(np.arange(frames), m.frame_count - 1)
    joints = m.joints[idx]
    if joints.shape[0] < 2:
        raise ValueError(f"clip {motion.name!r} has fewer than 2 frames")
    return encode(joints, fps)


def window_features(motions, frames: int, fps: float) -> np.ndarray:
    """(N, frames, 67) float32 features of N Motions (:func:`motion_window`)."""
    return np.stack([motion_window(m, frames, fps) for m in motions]).astype(np.float32)


class BuiltinGenerator:
    """The built-in generator (module docstring).

    Attributes:
        config: the ``ModelConfig``.
        model: the ``Denoiser`` on ``device``.
        diffusion: its ``Diffusion`` process.
        mean, std: (67,) float32 tensors on ``device``: feature normalisation.
        history: list of dicts recording pretraining and fine-tuning runs.
    """

    name = "builtin"
    fine_tunable = True

    def __init__(self, config: ModelConfig, mean, std, state_dict: dict | None = None, seed: int = 0, device="cpu",
                 history: list | None = None):
        config.check()
        self.config = config
        self.device = torch.device(device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            self.model = Denoiser(config)
        if state_dict is not None:
            self.model.load_state_dict(state_dict)
        self.model.to(self.device).eval()
        self.diffusion = Diffusion(config.diffusion_steps)
        self.mean = torch.as_tensor(np.asarray(mean, np.float32), device=self.device)
        self.std = torch.clamp(torch.as_tensor(np.asarray(std, np.float32), device=self.device), min=MIN_STD)
        if self.mean.shape != (FEATURE_DIM,) or self.std.shape != (FEATURE_DIM,):
            raise ValueError(f"feature mean and std must be ({FEATURE_DIM},)")
        self.history = list(history or [])

    @classmethod
    def from_motions(cls, motions, config: ModelConfig, seed: int = 0, device="cpu") -> "BuiltinGenerator":
        """A new (untrained) generator whose feature normalisation is that of ``motions``."""
        feats = window_features(motions, config.frames, config.fps).reshape(-1, FEATURE_DIM)
        return cls(config, feats.mean(0), feats.std(0), seed=seed, device=device)

    @property
    def parameter_count(self) -> int:
        return int(sum(p.numel() for p in self.model.parameters()))

    # --------------------------------------------------------------------------------------- data

    def tokens(self, conditions) -> torch.Tensor:
        """(N, L) int64 token ids of N text conditions, on the generator's device."""
        return torch.as_tensor(token_ids(list(conditions), self.config.text_buckets), device=self.device)

    def normalise(self, features) -> torch.Tensor:
        """Normalised (N, F, 67) float32 tensor on the device from raw features (N, F, 67)."""
        x = torch.as_tensor(np.asarray(features, np.float32), device=self.device)
        return (x - self.mean) / self.std

    def training_data(self, motions) -> tuple[torch.Tensor, torch.Tensor]:
        """(x0 (N, F, 67) normalised features, tokens (N, L)) of Motions paired with their ``condition``."""
        motions = list(motions)
        feats = window_features(motions, self.config.frames, self.config.fps)
        return self.normalise(feats), self.tokens([m.condition for m in motions])

    def loss(self, x0: torch.Tensor, tokens: torch.Tensor, rng: torch.Generator) -> torch.Tensor:
        """Per-sample denoising MSE (B,) of normalised x0 (B, F, 67) with steps and noise drawn from ``rng``
        (a CPU ``torch.Generator``)."""
        b = x0.shape[0]
        t = torch.randint(0, self.diffusion.steps, (b,), generator=rng).to(self.device)
        noise = torch.randn(x0.shape, generator=rng).to(self.device)
        return self.diffusion.loss(self.model, x0, tokens, t, noise)

    # ------------------------------------------------------------------------------------ sampling

    def sample(self, conditions, seed: int = 0, batch: int = 256, name_prefix: str = "gen_", progress=None) -> list:
        """One Motion per text condition (module docstring), named ``<name_prefix><i:06d>``.

        The initial noise of sample i comes from a CPU generator seeded with ``seed`` for the whole
        list, so the same weights, conditions, seed and batch give the same motions.

        Args:
            conditions: N text prompts.
            seed: sampling seed.
            batch: samples denoised together.
            progress: optional ``fn(count)`` told after each batch.
        """
        from morph_warp.motion.motion import Motion

        conditions = [str(c) for c in conditions]
        cfg = self.config
        rng = torch.Generator().manual_seed(int(seed))
        noise_all = torch.randn((len(conditions), cfg.frames, FEATURE_DIM), generator=rng)
        out = []
        self.model.eval()
        for start in range(0, len(conditions), max(1, int(batch))):
            chunk = conditions[start:start + max(1, int(batch))]
            noise = noise_all[start:start + len(chunk)].to(self.device)
            x0 = self.diffusion.sample(self.model, self.tokens(chunk), cfg.frames, cfg.sample_steps, noise)
            feats = (x0 * self.std + self.mean).cpu().numpy()
            for k, text in enumerate(chunk):
                i = start + k
                joints = decode(feats[k], cfg.fps)
                out.append(Motion(joints=joints, fps=cfg.fps, condition=text, name=f"{name_prefix}{i:06d}",
                                  source={"format": "generated", "generator": self.name, "seed": int(seed), "index": i}))
            if progress is not None:
                progress(len(chunk))
        return out

    # ---------------------------------------------------------------------------------- save, load

    def state(self) -> dict:
        """The file's dict (module docstring)."""
        from morph_warp import __version__

        return {
            "format": FORMAT, "format_version": FORMAT_VERSION, "model_config": dataclasses.asdict(self.config),
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "feature_mean": self.mean.detach().cpu().clone(), "feature_std": self.std.detach().cpu().clone(),
            "history": _plain(self.history), "versions": {"morph-warp": str(__version__), "torch": str(torch.__version__)},
        }

    def save(self, path) -> Path:
        """Write the generator to ``path`` atomically (temporary file beside it, fsync, rename)."""
        import os

        from morph_warp.atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                torch.save(self.state(), fh)
                fh.flush()
                os.fsync(fh.fileno())
        return path

    @classmethod
    def load(cls, path, device="cpu") -> "BuiltinGenerator":
        """Read a generator file (``torch.load(weights_only=True)``).

        Raises:
            InputError: missing or unreadable file, not a generator file, a newer format, or weights
                that do not fit the stored model config.
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(path, "no such generator file" if not path.exists() else "not a regular file")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as err:  # torch.load's errors for foreign or truncated files vary by version
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise InputError(path, f"unreadable generator file ({first})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise InputError(path, "not a morph-warp generator file")
        if int(data.get("format_version", 0)) > FORMAT_VERSION:
            raise InputError(path, f"generator format version {data['format_version']} is newer than this morph-warp reads")
        try:
            known = {f.name for f in dataclasses.fields(ModelConfig)}
            config = ModelConfig(**{k: v for k, v in dict(data["model_config"]).items() if k in known})
            return cls(config, data["feature_mean"].numpy(), data["feature_std"].numpy(), state_dict=data["state_dict"],
                       device=device, history=data.get("history", []))
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise InputError(path, f"generator file does not hold a usable model ({first})") from None

    def copy(self) -> "BuiltinGenerator":
        """An independent copy (same weights, normalisation and history)."""
        return BuiltinGenerator(dataclasses.replace(self.config), self.mean.cpu().numpy(), self.std.cpu().numpy(),
                                state_dict={k: v.detach().clone() for k, v in self.model.state_dict().items()},
                                device=self.device, history=[dict(h) for h in self.history])


def _plain(value):
    """History records as what ``torch.load(weights_only=True)`` reads: dicts, lists, str, numbers, bools, None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    # subclasses (numpy float64, torch's version string) would be pickled as their own class
    for kind in (bool, int, float, str):
        if isinstance(value, kind):
            return kind(value)
    if value is None:
        return None
    raise TypeError(f"generator history values must be plain, got {type(value).__name__}")
