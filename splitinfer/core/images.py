"""Images the capturing UAVs "take".

- LeNet: real held-out images from scikit-learn's bundled handwritten digits (8x8, 0-16), shipped
  in ``data/digits_heldout.npz`` by :mod:`splitinfer.lenet_training` so the runtime needs no
  scikit-learn; :func:`digits_to_input` is the one preprocessing used for training and serving.
- AlexNet / VGG16: no data set ships and nothing may be downloaded, so images are synthetic
  (seeded smooth colour fields with shapes), clearly labelled as such, unless ``--images DIR``
  gives real pictures (PNG/JPEG/BMP, resized to the net's input).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from splitinfer.core.errors import UserError
from splitinfer.core.netnames import INPUT_SHAPES
from splitinfer.core.nets import check_net_name

HELDOUT_DIGITS = Path(__file__).parents[1] / "data" / "digits_heldout.npz"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
# ImageNet channel statistics, the usual input normalisation for AlexNet / VGG16.
_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


@dataclass
class ImageSet:
    images: list[torch.Tensor]  # each (1, C, H, W) float32
    labels: list[int] | None
    source: str  # what the images are, for reports

    def __len__(self) -> int:
        return len(self.images)


def digits_to_input(pixels: np.ndarray) -> torch.Tensor:
    """8x8 digits (N, 8, 8) with values 0..16 -> LeNet inputs (N, 3, 32, 32) in [0, 1]."""
    x = torch.as_tensor(np.asarray(pixels, dtype=np.float32) / 16.0).unsqueeze(1)
    x = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False)
    return x.expand(-1, 3, -1, -1).contiguous()


def heldout_digits() -> tuple[np.ndarray, np.ndarray]:
    if not HELDOUT_DIGITS.is_file():
        raise UserError(f"held-out digits missing ({HELDOUT_DIGITS}); run python -m splitinfer.lenet_training")
    data = np.load(HELDOUT_DIGITS)
    return data["pixels"], data["labels"]


def synthetic_images(shape: tuple[int, int, int], count: int, seed: int) -> list[torch.Tensor]:
    """Seeded smooth colour fields with a bright rectangle: image-like, not white noise."""
    gen = torch.Generator().manual_seed(seed)
    c, h, w = shape
    out = []
    for _ in range(count):
        coarse = torch.rand((1, c, 7, 7), generator=gen)
        img = F.interpolate(coarse, size=(h, w), mode="bicubic", align_corners=False).clamp(0, 1)
        y0, x0 = (torch.randint(0, h // 2, (1,), generator=gen).item(), torch.randint(0, w // 2, (1,), generator=gen).item())
        img[:, :, y0: y0 + h // 4, x0: x0 + w // 4] = torch.rand((1, c, 1, 1), generator=gen)
        out.append(((img - _MEAN) / _STD).contiguous())
    return out


def folder_images(folder: str | Path, shape: tuple[int, int, int]) -> list[torch.Tensor]:
    from PIL import Image, UnidentifiedImageError

    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"--images: not a folder: {folder}")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise UserError(f"--images: no {'/'.join(IMAGE_SUFFIXES)} files in {folder}")
    c, h, w = shape
    out = []
    for path in files:
        try:
            with Image.open(path) as im:
                arr = np.asarray(im.convert("RGB").resize((w, h), Image.BILINEAR), dtype=np.float32) / 255.0
        except (UnidentifiedImageError, OSError) as exc:
            raise UserError(f"--images: cannot read {path.name}: {exc}") from None
        x = torch.from_numpy(arr).permute(2, 0, 1).unsqueeze(0)
        out.append(((x - _MEAN) / _STD).contiguous() if c == 3 else x[:, :c].contiguous())
    return out


def image_set(net: str, seed: int = 0, images_dir: str | Path | None = None, count: int = 64) -> ImageSet:
    """The images a run's capturing UAVs take, by net (see module docstring)."""
    check_net_name(net)
    shape = INPUT_SHAPES[net]
    if images_dir is not None:
        return ImageSet(folder_images(images_dir, shape), None, f"{images_dir} ({net} input {shape})")
    if net == "lenet":
        pixels, labels = heldout_digits()
        x = digits_to_input(pixels)
        return ImageSet([x[i: i + 1].clone() for i in range(len(x))], [int(v) for v in labels],
                        f"scikit-learn digits, held-out split ({len(x)} images)")
    return ImageSet(synthetic_images(shape, count, seed), None, f"synthetic images (seed {seed}), not real photos")
