"""Camera images: preprocessing to the encoder's input, the five augmentations of 3.3.1, and the
contrastive loss of eq. 8."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from torchvision.transforms import v2

from train import spec


def preprocess(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """uint8 RGB ``[H, W, 3]`` or ``[N, H, W, 3]`` -> float32 ``[N, 3, H, W]`` in [0, 1].

    The same mapping the encoder card states (scale 1/255, mean 0, std 1, NCHW, RGB).
    """
    t = torch.as_tensor(np.asarray(images)) if not isinstance(images, torch.Tensor) else images
    if t.dtype != torch.uint8:
        raise TypeError(f"camera images must be uint8 RGB, got {t.dtype}")
    if t.ndim == 3:
        t = t.unsqueeze(0)
    if t.ndim != 4 or t.shape[-1] != 3:
        raise ValueError(f"camera images must be [N, H, W, 3], got {tuple(t.shape)}")
    if tuple(t.shape[1:3]) != (spec.IMAGE_HEIGHT, spec.IMAGE_WIDTH):
        raise ValueError(f"camera images must be {spec.IMAGE_HEIGHT}x{spec.IMAGE_WIDTH}, got {tuple(t.shape[1:3])}")
    return t.permute(0, 3, 1, 2).float().div_(255.0).contiguous()


def augmentation() -> v2.Transform:
    """The stochastic composition of 3.3.1 on one float image ``[3, H, W]`` in [0, 1].

    Random perspective, colour jitter, grayscale, cutout and Gaussian blur, with no crop, resize
    or flip (they would change the spatial layout the policy needs). The cutout is limited to
    2-8 % of the image with aspect ratio 0.5-2 (the paper's "limited area and aspect ratio").
    """
    return v2.Compose(
        [
            v2.RandomPerspective(distortion_scale=0.15, p=0.5),
            v2.RandomApply([v2.ColorJitter(brightness=0.4, contrast=0.4, saturation=0.4, hue=0.05)], p=0.8),
            v2.RandomGrayscale(p=0.2),
            v2.RandomErasing(p=0.5, scale=(0.02, 0.08), ratio=(0.5, 2.0), value=0.0),
            v2.RandomApply([v2.GaussianBlur(kernel_size=9, sigma=(0.1, 2.0))], p=0.5),
        ]
    )


def augment_batch(transform: v2.Transform, images: torch.Tensor) -> torch.Tensor:
    """Apply ``transform`` to each image independently (v2 on a batch would share parameters)."""
    return torch.stack([transform(img) for img in images]).clamp_(0.0, 1.0)


def dif(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Normalised Euclidean distance of eq. 8 for features in [0, 1]^D: ||a - b|| / sqrt(D), in [0, 1]."""
    return torch.linalg.vector_norm(a - b, dim=-1) / math.sqrt(a.shape[-1])


def contrastive_loss(z_i: torch.Tensor, z_i2: torch.Tensor, z_j: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Eq. 8, averaged over the batch: Dif(z_i, z_i') + [1 - Dif(z_i, z_j)].

    Returns (loss, mean positive Dif, mean negative Dif).
    """
    pos = dif(z_i, z_i2)
    neg = dif(z_i, z_j)
    return (pos + (1.0 - neg)).mean(), pos.mean().detach(), neg.mean().detach()


class FrozenEncoder:
    """A trained (or, for smoke tests, random) encoder used as a fixed feature extractor.

    ``__call__`` maps one uint8 RGB camera image to its 256 features (float32 NumPy) and keeps
    the time it took, so trainers can log the encoder's share of the step time.
    """

    def __init__(self, encoder: torch.nn.Module, source: str, device: str = "cpu") -> None:
        self.device = torch.device(device)
        # channels-last: 1.23x faster fp32 convs on this CPU (1.35 s vs 1.67 s for 24 images at
        # 1 thread), features within 3e-5 of the default layout (tract/onnxruntime parity is 1e-4)
        self.encoder = encoder.to(self.device).to(memory_format=torch.channels_last).eval()
        for p in self.encoder.parameters():
            p.requires_grad_(False)
        self.source = source
        self.seconds = 0.0
        self.calls = 0

    @torch.no_grad()
    def __call__(self, image: np.ndarray) -> np.ndarray:
        import time

        t0 = time.perf_counter()
        z = self.encoder(preprocess(image).to(self.device).contiguous(memory_format=torch.channels_last))[0].cpu().numpy().astype(np.float32)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return z

    def mean_ms(self) -> float:
        return 1000.0 * self.seconds / max(self.calls, 1)


def weights_digest(state_dict: dict) -> str:
    """Short sha256 of a module's weights: names which encoder made a set of stored features,
    so features from one encoder are never fitted or flown with another."""
    import hashlib

    h = hashlib.sha256()
    for k in sorted(state_dict):
        h.update(k.encode())
        h.update(state_dict[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def encoder_from_onnx(path: Path, flag: str) -> torch.nn.Module:
    """``networks.Encoder`` with the weights of an exported ``encoder.onnx`` (fp16-stored weights
    restored to fp32); ``flag`` names the option that gave ``path`` in the error."""
    from train.latency import torch_encoder_from_onnx

    if not Path(path).exists():
        raise FileNotFoundError(f"{flag} {path}: no such file (an exported encoder.onnx or an encoder checkpoint)")
    return torch_encoder_from_onnx(Path(path))


def load_frozen_encoder(checkpoint, seed: int, device: str = "cpu") -> FrozenEncoder:
    """From an ``encoder`` checkpoint or an exported ``encoder.onnx``, or a seeded random encoder
    when ``checkpoint`` is None."""
    from train.common import load_checkpoint
    from train.networks import Encoder

    torch.manual_seed(seed)
    enc = Encoder()
    if checkpoint is None:
        return FrozenEncoder(enc, f"random(seed={seed})", device)
    if Path(checkpoint).suffix == ".onnx":  # a shipped encoder.onnx: the weights the runtime flies
        return FrozenEncoder(encoder_from_onnx(Path(checkpoint), "--encoder-checkpoint"), str(checkpoint), device)
    ckpt = load_checkpoint(checkpoint)
    if ckpt.get("kind") != "encoder":
        raise ValueError(f"{checkpoint}: an {ckpt.get('kind')!r} checkpoint, not an encoder (train one with `python -m train encoder`)")
    enc.load_state_dict(ckpt["model"])
    return FrozenEncoder(enc, str(checkpoint), device)
