"""Train the bundled LeNet-5 on scikit-learn's handwritten digits (reproducible).

    python -m splitinfer.lenet_training                  # writes a new folder runs/lenet-digits-DATE-TIME/
    python -m splitinfer.lenet_training --out DIR        # or into DIR
    python -m splitinfer.lenet_training --install        # replace the packaged weights (splitinfer/data)

Needs scikit-learn (``pip install -e '.[train]'``).

The 1,797 8x8 digits are split 80/20, stratified, with a fixed seed; the held-out 20 % is
saved (``digits_heldout.npz``) for the runtime's capturing UAVs and never trained on. Weights are
written in the same state-dict format as torchvision's models (``features.0.weight`` ...).
Training runs on one thread so the result is the same on every machine of this kind.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from splitinfer.core.images import digits_to_input
from splitinfer.core.nets import LeNet5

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
    from splitinfer.cli import DefaultsFormatter
    from splitinfer.core.extras import MissingExtra, require

    try:
        require("retraining LeNet", "sklearn")
    except MissingExtra as exc:
        print(f"lenet_training: error: {exc}", file=sys.stderr)
        return 2

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=DefaultsFormatter)
    p.add_argument("--epochs", type=int, default=40, help="passes over the 1,437 training images")
    p.add_argument("--seed", type=int, default=0, help="seed of the split, the initial weights and the batches")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, metavar="DIR",
                       help="folder to write into (default: a new folder runs/lenet-digits-DATE-TIME)")
    where.add_argument("--install", action="store_true",
                       help=f"write into the package ({DATA_DIR}), replacing the bundled weights")
    args = p.parse_args(argv)
    out = DATA_DIR if args.install else args.out or Path("runs") / time.strftime("lenet-digits-%Y%m%d-%H%M%S")
    try:
        model, result = train(args.epochs, args.seed)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.startswith("sklearn"):
            raise SystemExit("splitinfer.lenet_training needs scikit-learn: pip install -e '.[train]'") from None
        raise
    out.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), out / "lenet_digits.pt")
    x_te, y_te = result["heldout"]
    np.savez_compressed(out / "digits_heldout.npz", pixels=x_te, labels=y_te.astype(np.int64))
    (out / "lenet_digits.json").write_text(json.dumps(result["stats"], indent=2) + "\n")
    print(json.dumps(result["stats"]))
    print(f"wrote {out}/lenet_digits.pt, digits_heldout.npz, lenet_digits.json"
          + ("" if args.install else "; --install puts them in the package"), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
