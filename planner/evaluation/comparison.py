"""Every planner over the same seeded runs, scored on the cost model (``splitinfer plan``).

For each planner and seed: the scenario's workload is played slot by slot (:func:`run_planner`);
per request the FIFO-queued latency the runtime is predicted to show (:func:`splitinfer.core.plan.evaluate`)
and the paper's isolated latency; per slot constraint respect (:mod:`planner.evaluation.respect`), hot-cell
coverage, shared bytes and decision time (for the learned planners also the policy's time per
layer decision and the search's time per slot, reported apart). A slot whose plan the swarm would
refuse (:mod:`planner.evaluation.refusal`) is counted by kind (``refused_slots``, ``refused_by``)
and its requests (``refused_requests``) add no latency: on the swarm they fail.

Two gaps per planner, both on the mean queued latency over the same seeded slots:
``gap_to_bound`` against ``best-known``'s per-slot reference (when ``best-known`` is in the list):
its position-free proven lower bound, the optimum itself on slots it solved exactly, which holds
for every planner's plan of the same slot (:mod:`planner.planners.best_known`); and ``gap_to_best``
against the best planner in the list (a heuristic's plan where no slot is exact). ``reference``
says ``"exact"`` when every slot was solved exactly (then the gap is to the optimum), else
``"bound"``; :func:`bound_summary` says how many slots were exact and how far the relaxation lies
below the optimum where it is known.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from splitinfer.core.config import Scenario
from splitinfer.core.plan import SlotPlan

from planner.evaluation.episodes import run_planner
from planner.evaluation.refusal import refused_for
from planner.evaluation.respect import Respect, respect
from planner.planners.registry import make_planner


@dataclass
class PlannerStats:
    planner: str
    latencies: list[float] = field(default_factory=list)
    isolated: list[float] = field(default_factory=list)
    shared: int = 0
    respect: Respect = field(default_factory=lambda: Respect(0, 0, 0, 0, True))
    slots: int = 0
    hot_ok: int = 0
    decision_s: list[float] = field(default_factory=list)
    per_layer_s: list[float] = field(default_factory=list)
    polish_s: list[float] = field(default_factory=list)
    slot_totals: list[float] = field(default_factory=list)
    slot_info: list[dict] = field(default_factory=list)
    refused: dict[str, int] = field(default_factory=dict)  # slots whose plan the swarm would refuse, by kind
    refused_requests: int = 0  # their requests, which no latency counts

    def add(self, state, plan, cost) -> None:
        self.latencies += [r.predicted_s for r in cost.requests.values()]
        self.isolated += [r.isolated_s for r in cost.requests.values()]
        self.shared += cost.total_shared_bytes
        why = refused_for(cost.violations)
        if why is not None:
            self.refused[why.kind] = self.refused.get(why.kind, 0) + 1
            self.refused_requests += len(state.requests)
        if why is not None and why.kind == "plan":  # no cells or routes to check
            r = Respect(0, 0, 0, len(state.requests), False)
        else:
            r = respect(state, plan)
        self.respect = self.respect + r
        self.slots += 1
        self.hot_ok += r.hot_covered
        self.slot_totals.append(sum(r.predicted_s for r in cost.requests.values()))
        if not isinstance(plan, SlotPlan):  # what the planner raised or returned instead: no timings to read
            return
        self.decision_s.append(plan.decision_s)
        n_layer = len(state.requests) * state.profile.n_layers
        if n_layer:
            self.per_layer_s.append(plan.info.get("per_layer_s", plan.decision_s / n_layer))
        if "polish_s" in plan.info:
            self.polish_s.append(plan.info["polish_s"])
        if "bound_s" in plan.info:
            n = len(state.requests)
            self.slot_info.append({"slot": state.slot, "requests": n, "status": plan.info["status"],
                                   "mean_s": plan.info["mean_s"], "bound_s": plan.info["bound_s"],
                                   "free_bound_s": plan.info["free_bound_s"], "gap": plan.info["gap"],
                                   **({"relaxed_bound_s": plan.info["relaxed_bound_s"]}
                                      if "relaxed_bound_s" in plan.info else {})})

    def summary(self) -> dict:
        """Everything but the gaps (:func:`with_gaps` adds them, across planners)."""
        lat = np.array(self.latencies) if self.latencies else np.array([np.nan])
        mean = float(lat.mean())
        return {
            "planner": self.planner,
            "requests": len(self.latencies),
            "mean_s": mean,
            "p95_s": float(np.percentile(lat, 95)),
            "isolated_mean_s": float(np.mean(self.isolated)) if self.isolated else float("nan"),
            "respect_steps": self.respect.steps_ok / max(self.respect.steps, 1),
            "respect_requests": self.respect.requests_ok / max(self.respect.requests, 1),
            "hot_coverage": self.hot_ok / max(self.slots, 1),
            "shared_bytes_per_request": self.shared / max(len(self.latencies), 1),
            "decision_ms_per_slot": 1e3 * float(np.mean(self.decision_s)),
            "decision_ms_per_layer": 1e3 * float(np.mean(self.per_layer_s)) if self.per_layer_s else 0.0,
            "polish_ms_per_slot": 1e3 * float(np.mean(self.polish_s)) if self.polish_s else None,
            "refused_slots": sum(self.refused.values()),
            "refused_by": dict(self.refused),
            "refused_requests": self.refused_requests,
            **({"slots": self.slot_info} if self.slot_info else {}),
        }


def evaluate_planners(scenario: Scenario, planners: list[str], seeds: list[int], progress=None,
                      planner_kwargs: dict | None = None) -> tuple[list[dict], str | None]:
    """Summaries per planner, and what ``gap_to_bound`` measures against (``"exact"``, ``"bound"``, None)."""
    stats = {name: PlannerStats(name) for name in planners}
    for name in planners:
        for seed in seeds:
            s = replace(scenario, seed=seed)
            planner = make_planner(name, s, **(planner_kwargs or {}).get(name, {}))
            for state, plan, cost in run_planner(planner, s):
                stats[name].add(state, plan, cost)
            if progress:
                progress(name, seed)
    return with_gaps([stats[name].summary() for name in planners], scenario.mobility_cells)


#: the planner whose per-slot bounds the gaps are measured against
REFERENCE = "best-known"


def bound_summary(results: list[dict]) -> dict | None:
    """What the bound is made of over the reference's slots: ``slots``, ``exact`` (slots with
    requests proven optimal), ``empty`` (slots without requests), ``bound_s`` (mean bound per request) and, over the exact slots with requests, how
    far the MILP relaxation's bound lies below the optimum (``relaxation_gap``, None without any)."""
    slots = next((r.get("slots") for r in results if r["planner"] == REFERENCE), None)
    if not slots:
        return None
    n = sum(s["requests"] for s in slots)
    exact = [s for s in slots if s["status"] == "exact" and s["requests"] and "relaxed_bound_s" in s]
    opt = sum(s["mean_s"] * s["requests"] for s in exact)
    relaxed = sum(s["relaxed_bound_s"] * s["requests"] for s in exact)
    return {"slots": len(slots), "exact": sum(s["status"] == "exact" and s["requests"] > 0 for s in slots),
            "empty": sum(s["requests"] == 0 for s in slots),
            "bound_s": sum(s["free_bound_s"] * s["requests"] for s in slots) / n if n else None,
            "exact_requests": sum(s["requests"] for s in exact),
            "relaxation_gap": (1.0 - relaxed / opt) if opt else None}


def bound_note(b: dict) -> str:
    """One line on what the bound is made of (:func:`bound_summary`)."""
    empty = f" ({b['empty']} more with no request)" if b.get("empty") else ""
    line = (f"best-known: {b['exact']} of {b['slots'] - b.get('empty', 0)} slots with requests proven optimal "
            f"(listed exhaustively, or the best plan meets the bound){empty}; the others are the best plan the "
            "searches found, bounded by the larger of the MILP relaxation (isolated latency at the best rate "
            "the grid allows, any formation) and the queues at the capture UAVs (at that rate)")
    if b["relaxation_gap"] is not None:
        line += (f"; on the {b['exact_requests']} requests of the proven slots the relaxation lies "
                 f"{100 * b['relaxation_gap']:.1f} % below the optimum")
    return line


def with_gaps(results: list[dict], mobility_cells: int = 0) -> tuple[list[dict], str | None]:
    """``results`` (summaries of the same seeded slots) with ``gap_to_best`` and ``gap_to_bound``
    filled in, and what the bound is (``"exact"``, ``"bound"``, None): also for summaries from
    separate runs (``benchmarks/planners.py`` runs each planner on its own)."""
    means = [r["mean_s"] for r in results if r["requests"]]
    best = min(means) if means else None
    bound, reference = None, None
    slots = next((r.get("slots") for r in results if r["planner"] == REFERENCE), None)
    if slots:
        n = sum(s["requests"] for s in slots)
        bound = sum(s["free_bound_s"] * s["requests"] for s in slots) / n if n else None
        exact = all(s["status"] == "exact" for s in slots) and not mobility_cells
        reference = "exact" if exact else "bound"
    out = [{**r, "gap_to_best": (r["mean_s"] / best - 1.0) if best else None,
            "gap_to_bound": (r["mean_s"] / bound - 1.0) if bound else None} for r in results]
    return out, reference
