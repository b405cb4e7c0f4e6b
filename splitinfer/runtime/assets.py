"""The net the swarm serves, as the coordinator holds it: its costs, its units, its images.

:class:`NetAssets` owns the net's profile (:func:`splitinfer.core.costs.net_profile`), its
unit specs (what each worker is configured with), the image set requests are captured from, and
the (net, seed, weights) they were made for, so a session of another net prepares them again.
:func:`weights_msg` says where the workers' weights come from.
"""
from __future__ import annotations

from splitinfer.core.errors import UserError


class NetAssets:
    """Prepared by :meth:`prepare`; nothing before."""

    def __init__(self, images_dir: str | None = None) -> None:
        self._images_dir = images_dir
        self._profile = None
        self._images = None
        self._specs = None
        self._key = None

    def prepare(self, scenario) -> None:
        from splitinfer.core.costs import net_profile
        from splitinfer.core.images import image_set
        from splitinfer.core.nets import unit_specs

        self._profile = net_profile(scenario.net)
        self._images = image_set(scenario.net, scenario.seed, self._images_dir)
        self._specs = unit_specs(scenario.net)
        self._key = _key(scenario)

    def stale(self, scenario) -> bool:
        """``scenario`` serves another net, seed or weights than those prepared."""
        return self._key != _key(scenario)

    @property
    def profile(self):
        return self._profile

    @property
    def images(self):
        return self._images

    @property
    def specs(self):
        return self._specs

    def image(self, image: int):
        """The tensor of image ``image``, as a capture sends it."""
        return self._images.images[image]

    def label(self, image: int) -> int | None:
        labels = self._images.labels
        return labels[image] if labels else None

    def output_shape(self) -> tuple:
        """The shape of a result's logits: one image's."""
        return (1, *self._profile.layers[-1].out_shape)


def _key(scenario) -> tuple:
    return (scenario.net, scenario.seed, scenario.weights)


def weights_msg(scenario) -> dict:
    """Where the workers load the weights from: bundled, made from the seed, or a file (which must exist)."""
    from pathlib import Path

    from splitinfer.core.weights import default_weights

    w = scenario.weights
    if w is None:
        path = default_weights(scenario.net)
        return {"mode": "bundled"} if path is not None and path.is_file() else {"mode": "seed"}
    if w == "seed":
        return {"mode": "seed"}
    path = Path(w).resolve()
    if not path.is_file():
        raise UserError(f"weights file not found: {w}")
    return {"mode": "file", "path": str(path)}
