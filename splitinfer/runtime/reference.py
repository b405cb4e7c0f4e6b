"""The reference check: each completed request's logits against the unsplit model's, bitwise."""
from __future__ import annotations

from typing import Any, Iterable

from splitinfer.core.config import Scenario
from splitinfer.runtime.records import RequestRecord


def check_reference(scenario: Scenario, records: Iterable[RequestRecord], images: list,
                    logits: dict[int, Any]) -> None:
    """Set ``matches_reference`` on every completed record: its logits equal the unsplit net's."""
    import torch

    from splitinfer.core.split_net import build_split_net

    done = [r for r in records if r.status == "completed"]
    if not done:
        return
    weights = scenario.weights
    net = build_split_net(scenario.net, scenario.seed, weights)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the workers' setting, so the same kernels run
    try:
        cache: dict[int, torch.Tensor] = {}
        with torch.inference_mode():
            for r in done:
                if r.image not in cache:
                    cache[r.image] = net.reference(images[r.image])
                r.matches_reference = bool(torch.equal(cache[r.image], logits[r.id]))
    finally:
        torch.set_num_threads(threads)
