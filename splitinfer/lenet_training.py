"""Train the bundled LeNet-5 on scikit-learn's handwritten digits (reproducible).

    python -m splitinfer.lenet_training [--epochs 40] [--seed 0] [--out splitinfer/data]

The 1,797 8x8 digits are split 80/20, stratified, with a fixed seed; the held-out 20 % is
saved (``digits_heldout.npz``) for the runtime's capturing UAVs and never trained on. Weights are
written in the same state-dict format as torchvision's models (``features.0.weight`` ...).
Training runs on one thread so the result is the same on every machine of this kind.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from splitinfer.images import digits_to_input
from splitinfer.nets import LeNet5

DATA_DIR = Path(__file__).parent / "data"


def split_digits(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from sklearn.datasets import load_digits
    from sklearn.model_selection import train_test_split

    digits = load_digits()
    pixels = digits.images.astype(np.uint8)  # values 0..16
    return train_test_split(pixels, digits.target, test_size=0.2, random_state=seed, stratify=digits.target)


def accuracy(model: nn.Module, x: torch.Tensor, y: torch.Tensor) -> float:
    model.eval()
    with torch.no_grad():
        return float((model(x).argmax(1) == y).float().mean())


def train(epochs: int = 40, seed: int = 0, batch: int = 64, lr: float = 1e-3) -> tuple[LeNet5, dict]:
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    x_tr, x_te, y_tr, y_te = split_digits(seed)
    xt, yt = digits_to_input(x_tr), torch.as_tensor(y_tr)
    xe, ye = digits_to_input(x_te), torch.as_tensor(y_te)
    model = LeNet5(num_classes=10)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = nn.CrossEntropyLoss()
    gen = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    for _ in range(epochs):
        model.train()
        for idx in torch.randperm(len(xt), generator=gen).split(batch):
            opt.zero_grad()
            loss_fn(model(xt[idx]), yt[idx]).backward()
            opt.step()
    stats = {
        "dataset": "sklearn.datasets.load_digits, 8x8 upscaled to 3x32x32",
        "train_images": len(xt), "heldout_images": len(xe), "epochs": epochs, "seed": seed,
        "train_accuracy": accuracy(model, xt, yt), "heldout_accuracy": accuracy(model, xe, ye),
        "train_seconds": round(time.perf_counter() - start, 1),
    }
    return model, {"stats": stats, "heldout": (x_te, y_te)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=DATA_DIR)
    args = p.parse_args(argv)
    model, result = train(args.epochs, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), args.out / "lenet_digits.pt")
    x_te, y_te = result["heldout"]
    np.savez_compressed(args.out / "digits_heldout.npz", pixels=x_te, labels=y_te.astype(np.int64))
    (args.out / "lenet_digits.json").write_text(json.dumps(result["stats"], indent=2) + "\n")
    print(json.dumps(result["stats"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
