"""The learned planner against greedy+search on every unseen swarm of the planner tables, paired over many slots.

The planner tables (:mod:`benchmarks.planners`) run the unseen swarms (no 5-UAV policy fits them,
so the net's any-swarm policy serves) for 10 seeded runs, and the 30- and 50-UAV ones once, for a
few slots, because ``search`` and ``best-known`` take seconds to minutes a slot there. This asks
one question of each with more slots: is the any-swarm policy's own plan (``imitation-raw``), and
the policy followed by the search (``imitation``), lower than ``greedy+search``? Each held-out
slot (a workload seed of 10,000 up, as :func:`planner.evaluation.episodes.workload_slot` draws
them; the UAVs at their start cells) is planned by every planner; the per-slot difference of mean
queued latency per request (the one cost model, :func:`splitinfer.core.plan.evaluate`) is
averaged, with its normal 95 % interval (mean +- 1.96 standard errors). Budgets are counts, so
a seeded run gives the same latencies on any machine; the decision times are this host's.

    python -m benchmarks.unseen_swarms                  # every unseen swarm, 100 slots each (minutes)
    python -m benchmarks.unseen_swarms --slots 10 --only unseen-lenet-30 --no-write

Not a test: it takes minutes.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from benchmarks import _results
from benchmarks.planners import SCENARIOS

SWARMS = [name for name in SCENARIOS if name.startswith("unseen-")]
BASELINE = "greedy+search"
LEARNED = ["imitation-raw", "imitation"]


def scenario_of(name: str):
    """The swarm exactly as the planner tables define it (their ``splitinfer plan`` arguments)."""
    from splitinfer.cli import plan_cmd
    from splitinfer.cli.options import scenario_from_args

    parser = argparse.ArgumentParser()
    plan_cmd.add_arguments(parser)
    return scenario_from_args(parser.parse_args(SCENARIOS[name][0]))


def measure(name: str, n_slots: int, seed: int) -> dict:
    """Every planner's mean queued latency per request and decision time on ``n_slots`` held-out slots."""
    from planner.evaluation.episodes import workload_slot
    from planner.evaluation.paired import compare
    from planner.planners.registry import make_planner
    from planner.policy.files import served_history
    from splitinfer.core.plan import evaluate

    scenario = scenario_of(name)
    planners = {p: make_planner(p, scenario) for p in [BASELINE, *LEARNED]}
    rng = np.random.default_rng([seed, 41])
    slots = []
    while len(slots) < n_slots:  # slots with requests: an empty one scores every planner 0
        state = workload_slot(scenario, rng)
        if state.requests:
            slots.append(state)
    means = {p: [] for p in planners}
    decide = {p: [] for p in planners}
    for state in slots:
        for p, planner in planners.items():
            plan = planner.plan(state)
            decide[p].append(plan.decision_s)
            means[p].append(evaluate(state, plan).mean_s)
    base = np.array(means[BASELINE])
    rows = {}
    for p in planners:
        c = compare(base, np.array(means[p]))  # base - p: positive where p is lower
        flip = [0.0 - x for x in (c["rel"], c["rel_ci95"][1], c["rel_ci95"][0])]  # p - base (0.0 - 0.0 is +0.0)
        rows[p] = {"mean_s": c["b_mean_s"], "diff_rel": flip[0], "ci95_rel": flip[1:],
                   "lower": c["b_lower"], "equal": c["equal"], "higher": c["b_higher"],
                   "decide_ms": 1e3 * statistics.median(decide[p])}
    return {"name": name, "scenario": scenario, "slots": n_slots, "rows": rows,
            "policy": served_history(planners["imitation-raw"]), "slot_ms": 1e3 * scenario.slot_s}


INTRO = ("The planner tables run each unseen swarm (no 5-UAV policy fits it: the net's any-swarm policy serves) "
         "for 10 seeded runs, and the 30- and 50-UAV ones once, for a few slots (`search` and `best-known` take "
         "seconds to minutes a slot there). Here the any-swarm policy's own plan (`imitation-raw`) and the policy "
         "followed by the search (`imitation`) are paired with `greedy+search` on many held-out slots of the same "
         "swarms (workload seeds of 10,000 up, UAVs at their start cells, slots with requests): per slot the "
         "difference of mean queued latency per request on the one cost model, averaged, with its normal 95 % "
         "interval (mean +- 1.96 standard errors); negative is lower than `greedy+search`. Budgets are counts, so "
         "the latencies reproduce on any machine; the decision times are this host's.\n")


def _against(x: dict) -> str:
    lo, hi = x["ci95_rel"]
    return f"{100 * x['diff_rel']:+.2f} % ({100 * lo:+.2f} to {100 * hi:+.2f} %)"


def _verdict(x: dict) -> str:
    if x["ci95_rel"][1] < 0:
        return "lower"
    return "higher" if x["ci95_rel"][0] > 0 else "level"


#: the sentence under a swarm's table for each :func:`_verdict` of ``imitation-raw``
VERDICTS = {"lower": f"`imitation-raw` is lower than `{BASELINE}`: the whole interval is below zero.",
            "higher": f"`imitation-raw` is higher than `{BASELINE}`: the whole interval is above zero (target missed).",
            "level": f"`imitation-raw` and `{BASELINE}` are level: the interval spans zero."}


def summary(results: list[dict]) -> str:
    """One line a swarm: each learned planner against the baseline, and the policy's decision time beside the slot."""
    rows = [[r["name"], _against(r["rows"]["imitation-raw"]), _verdict(r["rows"]["imitation-raw"]),
             _against(r["rows"]["imitation"]), f"{r['rows']['imitation-raw']['decide_ms']:.3g} / {r['slot_ms']:.0f}"]
            for r in results]
    return _results.table(["swarm", f"`imitation-raw` against `{BASELINE}`", "verdict",
                           f"`imitation` against `{BASELINE}`", "`imitation-raw` decision / slot (ms)"], rows)


def markdown(results: list[dict], seed: int) -> str:
    lines = [INTRO, summary(results)]
    for r in results:
        s = r["scenario"]
        unit, scale = ("ms", 1e3) if s.net == "lenet" else ("s", 1.0)
        hot = ",".join(map(str, s.hot_cells)) or s.n_hot_cells
        lines.append(f"**{r['name']}** ({s.net}, {s.uavs} UAVs, {s.grid.rows}x{s.grid.cols}, devices "
                     f"{','.join(s.devices)}, hot cells {hot}; {r['slots']} held-out slots, seed {seed}; "
                     f"slot {r['slot_ms']:.0f} ms)\n")
        rows = []
        for p, x in r["rows"].items():
            vs = "-" if p == BASELINE else _against(x)
            count = "-" if p == BASELINE else f"{x['lower']} / {x['equal']} / {x['higher']}"
            rows.append([f"`{p}`", f"{scale * x['mean_s']:.4g}", vs, count, f"{x['decide_ms']:.3g}"])
        lines.append(_results.table(["planner", f"mean ({unit})", f"against `{BASELINE}` (95 % interval)",
                                     "lower / equal / higher slots", "decision ms/slot (median)"], rows))
        lines.append(VERDICTS[_verdict(r["rows"]["imitation-raw"])] + "\n")
        lines += _results.policy_notes({f"{r['name']} imitation": r["policy"]}) + [""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slots", type=int, default=100, help="held-out slots per swarm")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--only", default=",".join(SWARMS), help="comma-separated swarm names")
    ap.add_argument("--no-write", action="store_true", help="print the section, do not write RESULTS.md")
    a = ap.parse_args()
    names = [n for n in a.only.split(",") if n]
    unknown = set(names) - set(SWARMS)
    if unknown or a.slots < 2:
        raise SystemExit(f"--only takes {', '.join(SWARMS)}; --slots at least 2")
    results = []
    for name in names:
        t0 = time.perf_counter()
        results.append(measure(name, a.slots, a.seed))
        print(f"{name}: {a.slots} slots in {time.perf_counter() - t0:.0f} s", flush=True)
    text = markdown(results, a.seed)
    print(text)
    if not a.no_write:
        _results.update_section("unseen_swarms", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
