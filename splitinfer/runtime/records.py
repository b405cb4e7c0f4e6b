"""What a run measured: one record per request (completed or failed, never absent) and a summary."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterable, Sequence


@dataclass
class RequestRecord:
    id: int
    slot: int
    source: int
    image: int
    route: list[int]
    positions: dict[int, int]  # uav -> cell during the request's slot
    predicted_s: float  # shared cost model, FIFO queueing behind the slot's other requests
    isolated_s: float  # the paper's latency: the same route on an idle swarm
    predicted_bytes: int
    status: str = "pending"  # "completed" | "failed"
    reason: str = ""
    measured_s: float | None = None  # capture to decision (wall clock, or modeled under the virtual clock)
    issued_s: float | None = None  # when its capture was sent, seconds after its slot started
    e2e_s: float | None = None  # coordinator's view: capture command sent -> decision received (real)
    bytes_sent: list[int] = field(default_factory=list)  # per hop, counted by the sender
    bytes_received: list[int] = field(default_factory=list)  # per hop, counted by the receiver
    hops: list[dict] = field(default_factory=list)  # compute segments and transfers, in order
    decided: int | None = None  # class decided by the last UAV
    label: int | None = None  # true class when the image set has labels
    matches_reference: bool | None = None  # logits bitwise equal to the unsplit model's
    overruns: int = 0
    rerouted: int = 0  # times it was re-planned around a lost UAV
    resumed_from: int | None = None  # layer whose surviving output it went on from (-1: captured again)

    def to_json(self) -> dict:
        d = asdict(self)
        d["positions"] = {str(k): v for k, v in self.positions.items()}
        return d


def percentile(values: Sequence[float], q: float) -> float | None:
    """Linear-interpolated percentile (q in 0..100, numpy's definition); None for no values."""
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else None


def summarize(records: Iterable[RequestRecord], clock_label: str, worker_stats: dict[int, dict],
              wall_s: float, startup_s: float) -> dict:
    recs = list(records)
    done = [r for r in recs if r.status == "completed"]
    failed = [r for r in recs if r.status != "completed"]
    measured = [r.measured_s for r in done]
    predicted = [r.predicted_s for r in done]
    ratios = [r.measured_s / r.predicted_s for r in done if r.predicted_s > 0]
    p50m, p50p = percentile(measured, 50), percentile(predicted, 50)
    reasons: dict[str, int] = {}
    for r in failed:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    labelled = [r for r in done if r.label is not None]
    return {
        "clock": clock_label,  # "measured" (real clock) or "modeled" (virtual clock)
        "requests": len(recs),
        "completed": len(done),
        "failed": len(failed),
        "failure_reasons": reasons,
        "measured_p50_s": p50m,
        "measured_p95_s": percentile(measured, 95),
        "predicted_p50_s": p50p,
        "predicted_p95_s": percentile(predicted, 95),
        "ratio_p50": (p50m / p50p) if p50m is not None and p50p else None,
        "median_ratio": percentile(ratios, 50),
        "ratio_p95": percentile(ratios, 95),
        "shared_bytes_sent": sum(sum(r.bytes_sent) for r in done),
        "shared_bytes_received": sum(sum(r.bytes_received) for r in done),
        "shared_bytes_predicted": sum(r.predicted_bytes for r in done),
        "matches_reference": sum(1 for r in done if r.matches_reference),
        "accuracy": (sum(1 for r in labelled if r.decided == r.label) / len(labelled)) if labelled else None,
        "overruns": sum(s.get("overruns", 0) for s in worker_stats.values()),
        "overrun_s": sum(s.get("overrun_s", 0.0) for s in worker_stats.values()),
        "late_layers": sum(s.get("late_layers", 0) for s in worker_stats.values()),
        "late_transfers": sum(s.get("late_transfers", 0) for s in worker_stats.values()),
        "rejected_frames": sum(s.get("rejected_frames", 0) for s in worker_stats.values()),
        "workers": {str(k): v for k, v in sorted(worker_stats.items())},
        "wall_s": wall_s,
        "startup_s": startup_s,
    }
