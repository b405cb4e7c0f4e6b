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
    lag_s: float | None = None  # host lag the emulated timeline absorbed, summed over the hops (real clock)

    def to_json(self) -> dict:
        d = asdict(self)
        d["positions"] = {str(k): v for k, v in self.positions.items()}
        return d


def percentile(values: Sequence[float], q: float) -> float | None:
    """Linear-interpolated percentile (q in 0..100, numpy's definition); None for no values."""
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else None


#: A run whose absorbed host lag exceeds this share of its modeled time says so in its summary.
LAG_WARN_SHARE = 0.05


def hop_lags(record: RequestRecord) -> list[float]:
    """Each hop's host lag (seconds): how late its bytes really arrived (transfers) or its compute
    really started (jobs) against the emulated timeline; 0 where the clock records none."""
    return [float(h.get("lag_s", 0.0)) for h in record.hops]


def lag_summary(done: Sequence[RequestRecord]) -> dict:
    """p50 / p95 / max of the host lag per hop and per request, and its share of the modeled time."""
    per_hop = [x for r in done for x in hop_lags(r)]
    per_req = [sum(hop_lags(r)) for r in done]
    modeled = sum(r.measured_s for r in done if r.measured_s)
    return {
        "hop_p50_s": percentile(per_hop, 50), "hop_p95_s": percentile(per_hop, 95),
        "hop_max_s": max(per_hop) if per_hop else None,
        "request_p50_s": percentile(per_req, 50), "request_p95_s": percentile(per_req, 95),
        "request_max_s": max(per_req) if per_req else None,
        "share": (sum(per_req) / modeled) if modeled else None,
        "hops": len(per_hop),
    }


def lag_warnings(lag: dict, label: str) -> list[str]:
    share = lag.get("share")
    if share is None or share <= LAG_WARN_SHARE:
        return []
    return [f"WARNING: the emulated timeline absorbed host lag worth {share:.1%} of the {label} time "
            f"(over {LAG_WARN_SHARE:.0%}; per request p95 {lag['request_p95_s'] * 1e3:.3f} ms): the host "
            f"is slow against this scenario's stages; a larger --time-dilation shrinks it"]


MEMORY_KEYS = ("weight_bytes", "real_weight_bytes", "rss_bytes", "pss_bytes")


def note_memory(memory: dict[int, dict], uav: int, slot_ready: dict) -> None:
    """Keep, per UAV, the largest of each slot's accounted m_j sum (``weight_bytes``), real weight
    tensor bytes, RSS and PSS, beside its budget."""
    m = memory.setdefault(uav, {"budget_bytes": slot_ready.get("budget_bytes")})
    for k in MEMORY_KEYS:
        v = slot_ready.get(k)
        if v is not None:
            m[k] = max(m.get(k, 0), int(v))


def summarize(records: Iterable[RequestRecord], clock_label: str, worker_stats: dict[int, dict],
              wall_s: float, startup_s: float, dilation: float = 1.0) -> dict:
    recs = list(records)
    done = [r for r in recs if r.status == "completed"]
    failed = [r for r in recs if r.status != "completed"]
    measured = [r.measured_s for r in done]
    predicted = [r.predicted_s for r in done]
    ratios = [r.measured_s / r.predicted_s for r in done if r.predicted_s > 0]
    drift = [r.measured_s - r.predicted_s for r in done]  # what the cost model does not predict
    p50m, p50p = percentile(measured, 50), percentile(predicted, 50)
    reasons: dict[str, int] = {}
    for r in failed:
        reasons[r.reason] = reasons.get(r.reason, 0) + 1
    labelled = [r for r in done if r.label is not None]
    for r in done:
        r.lag_s = sum(hop_lags(r))
    lag = lag_summary(done)
    e2e = [r.e2e_s / r.predicted_s for r in done if r.e2e_s is not None and r.predicted_s > 0]
    return {
        "clock": clock_label,  # "measured" (real clock) or "modeled" (virtual clock)
        "requests": len(recs),
        "completed": len(done),
        "failed": len(failed),
        "lost": sum(1 for r in failed if r.status != "failed"),  # neither outcome: a bug, always 0
        "failure_reasons": reasons,
        "measured_p50_s": p50m,
        "measured_p95_s": percentile(measured, 95),
        "predicted_p50_s": p50p,
        "predicted_p95_s": percentile(predicted, 95),
        "ratio_p50": (p50m / p50p) if p50m is not None and p50p else None,
        "median_ratio": percentile(ratios, 50),
        "ratio_p95": percentile(ratios, 95),
        "dilation": dilation,  # every modeled second ran this many wall seconds; measured ones divided by it
        "absorbed_lag": lag,
        "e2e_p50_s": percentile([r.e2e_s for r in done if r.e2e_s is not None], 50),
        "e2e_ratio_p50": percentile(e2e, 50),  # coordinator's send-to-receive time / predicted
        "e2e_ratio_p95": percentile(e2e, 95),
        "warnings": lag_warnings(lag, clock_label),
        "drift_p50_s": percentile(drift, 50),
        "drift_p95_s": percentile(drift, 95),
        "drift_mean_s": (sum(drift) / len(drift)) if drift else None,
        "shared_bytes_sent": sum(sum(r.bytes_sent) for r in done),
        "shared_bytes_received": sum(sum(r.bytes_received) for r in done),
        "shared_bytes_predicted": sum(r.predicted_bytes for r in done),
        "matches_reference": sum(1 for r in done if r.matches_reference),
        "accuracy": (sum(1 for r in labelled if r.decided == r.label) / len(labelled)) if labelled else None,
        "overruns": sum(s.get("overruns", 0) for s in worker_stats.values()),
        "overrun_s": sum(s.get("overrun_s", 0.0) for s in worker_stats.values()),
        "late_jobs": sum(s.get("late_jobs", 0) for s in worker_stats.values()),
        "late_transfers": sum(s.get("late_transfers", 0) for s in worker_stats.values()),
        "paced_s": sum(s.get("paced_s", 0.0) for s in worker_stats.values()),
        "rejected_frames": sum(s.get("rejected_frames", 0) for s in worker_stats.values()),
        "workers": {str(k): v for k, v in sorted(worker_stats.items())},
        "wall_s": wall_s,
        "startup_s": startup_s,
    }
