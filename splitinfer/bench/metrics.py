"""One row per planner from its sessions, confidence intervals over repeats, and the verdict.

Latency figures pool every completed request of every repeat; the confidence interval is over
the repeats' mean latencies (Student's t, 95 %), so it measures run-to-run noise of the runtime
on the identical workload. Constraint respect and hot-cell coverage come from
:func:`planner.evaluation.respect.respect` on each slot's state and plan, the same check ``splitinfer plan``
reports; predictions are the shared cost model's (:func:`splitinfer.core.plan.evaluate`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from splitinfer.runtime.records import percentile

#: two-sided 95 % Student t quantiles by degrees of freedom (1..30); above: the normal 1.96
_T95 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
        2.045, 2.042]

LADDER = (50, 90, 95, 99)


@dataclass
class Session:
    """What one planner did on the swarm for one repeat of the schedule."""

    planner: str
    repeat: int
    records: list  # RequestRecord, one per request of the schedule
    slots: list  # (SwarmState, SlotPlan) per slot, as the runtime planned them
    summary: dict  # the runtime's summary (splitinfer.runtime.records.summarize)
    issue: str = "at_offset"
    extra: dict = field(default_factory=dict)

    def predicted(self, rec) -> float:
        """One at a time nothing queues: compare with the isolated latency; else the FIFO one."""
        return rec.isolated_s if self.issue == "on_completion" else rec.predicted_s


def mean_ci(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and the half-width of its 95 % confidence interval (None with fewer than 2 values)."""
    vals = [v for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return None, None
    m = sum(vals) / len(vals)
    if len(vals) < 2:
        return m, None
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1))
    t = _T95[len(vals) - 2] if len(vals) - 1 <= len(_T95) else 1.96
    return m, t * sd / math.sqrt(len(vals))


def slot_stats(slots: list) -> dict:
    """Respect, coverage and decision time over a session's slots."""
    from planner.evaluation.respect import respect

    req_ok = reqs = steps_ok = steps = hot = 0
    decisions = []
    for state, plan in slots:
        r = respect(state, plan)
        req_ok += r.requests_ok
        reqs += r.requests
        steps_ok += r.steps_ok
        steps += r.steps
        hot += r.hot_covered
        decisions.append(plan.decision_s)
    return {"respect_requests": req_ok / reqs if reqs else None, "respect_steps": steps_ok / steps if steps else None,
            "hot_coverage": hot / len(slots) if slots else None, "decisions": decisions}


def planner_row(name: str, sessions: list[Session], slot_s: float, bound_s: float | None = None) -> dict:
    """The table row of one planner over its repeats."""
    done = [(s, r) for s in sessions for r in s.records if r.status == "completed"]
    measured = [r.measured_s for _, r in done]
    predicted = [s.predicted(r) for s, r in done]
    ratios = [r.measured_s / s.predicted(r) for s, r in done if s.predicted(r) > 0]
    total = sum(len(s.records) for s in sessions)
    failed = total - len(done)
    reasons: dict[str, int] = {}
    for s in sessions:
        for r in s.records:
            if r.status != "completed":
                reasons[r.reason] = reasons.get(r.reason, 0) + 1
    st = [slot_stats(s.slots) for s in sessions]
    decisions = [d for x in st for d in x["decisions"]]
    means = [_mean([r.measured_s for r in s.records if r.status == "completed"]) for s in sessions]
    mean, ci = mean_ci(means)
    shared = [sum(sum(r.bytes_sent) for r in s.records if r.status == "completed") for s in sessions]
    makespan = sum(_makespan(s) for s in sessions)
    row = {
        "planner": name, "repeats": len(sessions), "requests": total, "completed": len(done), "failed": failed,
        "failure_reasons": reasons,
        # slots whose plan the swarm could not fly (their requests failed with the reason)
        "plans_refused": sum((s.summary.get("plans_refused") or {}).get("count", 0) for s in sessions),
        **{f"measured_p{q}_s": percentile(measured, q) for q in LADDER},
        **{f"predicted_p{q}_s": percentile(predicted, q) for q in LADDER},
        "measured_mean_s": _mean(measured), "predicted_mean_s": _mean(predicted),
        "mean_ci95_s": ci, "repeat_means_s": means,
        "ratio_median": percentile(ratios, 50), "ratio_p90": percentile(ratios, 90),
        "ratio_p50": (percentile(measured, 50) / percentile(predicted, 50)) if measured and percentile(predicted, 50) else None,
        "shared_mb": (sum(shared) / len(shared) / 1e6) if shared else 0.0,
        "shared_mb_predicted": sum(r.predicted_bytes for _, r in done) / max(len(sessions), 1) / 1e6,
        "respect_requests": _mean([x["respect_requests"] for x in st]),
        "respect_steps": _mean([x["respect_steps"] for x in st]),
        "hot_coverage": _mean([x["hot_coverage"] for x in st]),
        "decision_ms_per_slot": 1e3 * _mean(decisions) if decisions else None,
        "decision_ms_max": 1e3 * max(decisions) if decisions else None,
        "slot_ms": 1e3 * slot_s,
        "fits_slot": bool(decisions) and max(decisions) <= slot_s,
        "throughput_per_s": len(done) / makespan if makespan > 0 else None,
        "matches_reference": sum(1 for _, r in done if r.matches_reference),
        "overruns": sum(r.overruns for _, r in done),
        "late_transfers": sum(1 for _, r in done for h in r.hops if h.get("k") == "tx" and h.get("late")),
        # a learned planner's policy file and what trained it, as its sessions served it (None for others)
        "policy": next((s.summary.get("policy") for s in sessions if s.summary.get("policy")), None),
    }
    if bound_s is not None:
        p99 = row["measured_p99_s"]
        row["latency_bound_s"] = bound_s
        row["sustained"] = failed == 0 and p99 is not None and p99 <= bound_s
    return row


def _mean(values):
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def _makespan(s: Session) -> float:
    """Sum over slots of first issue to last decision (the runtime's slot length in practice)."""
    by_slot: dict[int, list] = {}
    for r in s.records:
        if r.status == "completed":
            by_slot.setdefault(r.slot, []).append(r)
    total = 0.0
    for recs in by_slot.values():
        issued = [r.issued_s for r in recs if getattr(r, "issued_s", None) is not None]
        if len(issued) == len(recs):
            total += max(i + r.measured_s for i, r in zip(issued, recs)) - min(issued)
        else:
            total += max(r.measured_s for r in recs)
    return total


def verdict(rows: list[dict]) -> str:
    """Which planner is best on measured mean latency, by how much, and whether beyond noise."""
    ok = [r for r in rows if r["completed"] and r["failed"] == 0]
    bad = [r["planner"] for r in rows if r["failed"]]
    if not ok:
        return "NO VERDICT: no planner completed every request" + (f" (failures: {', '.join(bad)})" if bad else "")
    ranked = sorted(ok, key=lambda r: r["measured_mean_s"])
    best = ranked[0]
    why = [f"{best['planner']} is best: mean {_fmt_s(best['measured_mean_s'])} measured"]
    if len(ranked) > 1:
        second = ranked[1]
        gain = 1.0 - best["measured_mean_s"] / second["measured_mean_s"]
        why.append(f"{100 * gain:.1f} % below {second['planner']} ({_fmt_s(second['measured_mean_s'])})")
        if best["mean_ci95_s"] is None or second["mean_ci95_s"] is None:
            why.append("one repeat: run-to-run noise not measured (use --repeats N)")
        else:
            lo_gap = second["measured_mean_s"] - second["mean_ci95_s"] - (best["measured_mean_s"] + best["mean_ci95_s"])
            why.append("beyond run-to-run noise (95 % intervals apart)" if lo_gap > 0 else
                       f"within run-to-run noise (95 % intervals overlap: +-{_fmt_s(best['mean_ci95_s'])}, "
                       f"+-{_fmt_s(second['mean_ci95_s'])})")
        worst = ranked[-1]
        if worst is not second:
            why.append(f"worst {worst['planner']} at {_fmt_s(worst['measured_mean_s'])}")
    if bad:
        why.append(f"excluded for failed requests: {', '.join(bad)}")
    slow = [r["planner"] for r in rows if r["decision_ms_max"] is not None and not r["fits_slot"]]
    if slow:
        why.append(f"decisions longer than the slot: {', '.join(slow)}")
    unresp = [r["planner"] for r in rows if r["respect_requests"] is not None and r["respect_requests"] < 1]
    if unresp:
        why.append(f"constraint breaches: {', '.join(unresp)}")
    return "VERDICT: " + "; ".join(why)


def _fmt_s(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v * 1e3:.2f} ms" if v < 1 else f"{v:.3f} s"
