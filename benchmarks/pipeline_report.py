"""The pipelining section of RESULTS.md (:mod:`benchmarks.pipelining`), from one run's figures or
several runs' pooled."""
from __future__ import annotations

import statistics

from benchmarks.pipeline_serve import UAVS

#: the throughput the best configuration should reach, against the unsplit model in one thread
TARGET = 1.5


def ratios(runs: list[dict], base: float) -> list[float]:
    """The runs' ratios to the unsplit runs around each (runs saved without one: to the unsplit median)."""
    return [x["ratio"] if "ratio" in x else x["per_s"] / base for x in runs]


def median_ratio(runs: list[dict], base: float) -> float:
    return statistics.median(ratios(runs, base))


def ratio_cell(runs: list[dict], base: float, bold: bool = True) -> str:
    rs = ratios(runs, base)
    cell = f"**{statistics.median(rs):.2f}x**" if bold else f"{statistics.median(rs):.2f}x"
    return cell + (f" ({min(rs):.2f}-{max(rs):.2f})" if len(rs) > 1 else "")


def pooled(saved: list[dict]) -> dict:
    """One result from several runs' --out files: their rounds together, medians taken over all
    (the layer times, and so the stage labels, of the first; a configuration any run lacks is left out)."""
    if len(saved) == 1:
        return saved[0]
    if len({r["requests"] for r in saved}) > 1:
        raise SystemExit("pipelining: --from files with different --requests cannot be pooled")
    names = [n for n in saved[0]["swarms"] if all(n in r["swarms"] for r in saved)]
    base = [x for r in saved for x in r.get("unsplit_runs", [r["unsplit"]])]
    pairs = [x for r in saved for x in r["pair_runs"]]
    res = {**saved[0], "repeats": sum(r["repeats"] for r in saved), "unsplit": statistics.median(base),
           "unsplit_runs": base, "pair_runs": pairs,
           "swarms": {n: [x for r in saved for x in r["swarms"][n]] for n in names}}
    if all(isinstance(x, dict) for x in pairs):
        res["pair"] = statistics.median(x["per_s"] for x in pairs)
        if all("ratio" in x for x in pairs):
            res["pair_ratio"] = statistics.median(x["ratio"] for x in pairs)
    else:
        res["pair"] = statistics.median(x if not isinstance(x, dict) else x["per_s"] for x in pairs)
        res.pop("pair_ratio", None)
    return res


def markdown(res: dict) -> str:
    from benchmarks._results import table

    base = res["unsplit"]
    pair = res.get("pair_ratio", res["pair"] / base)
    pair_cell = ratio_cell(res["pair_runs"], base, bold=False) if "pair_ratio" in res else f"{pair:.2f}x"
    rows = [["unsplit, 1 process, 1 thread", f"{base:.1f}", "1.00x", "-", "-", "-", "-", "-"],
            ["2 unsplit processes at once (the cores' ceiling for two independent loops)", f"{res['pair']:.1f}",
             pair_cell, "-", "-", "-", "-", "-"]]
    for name, runs in res["swarms"].items():
        r = runs[0]
        middle = [x["middle_per_s"] for x in runs if x.get("middle_per_s")]
        # over every run, not the first: a request that failed, or whose logits differ, in any run shows
        done = f"{sum(x['completed'] for x in runs)}/{sum(x['requests'] for x in runs)}"
        if all("matches_reference" in x for x in runs):
            done += f" ({sum(x['matches_reference'] for x in runs)} bitwise)"
        rows.append([name, f"{statistics.median(x['per_s'] for x in runs):.1f}", ratio_cell(runs, base),
                     f"{statistics.median(middle):.1f}" if middle else "-", done,
                     r["uavs_computing"], f"{statistics.median(x['layers_at_once'] for x in runs):.2f}",
                     f"{r['hops_per_request']:.0f}"])
    times = ", ".join(f"{t * 1e3:.1f}" for t in res["layer_times"])
    bracketed = "pair_ratio" in res
    text = (f"Offline AlexNet, {res['requests']} requests at once over {UAVS} `--backend native` workers, "
            f"requests per second (first capture to last decision), median of {res['repeats']} runs taken in turn, "
            f"against the unsplit model in one process with one thread measured in the same run" +
            ("; the swarm opened once, one session a configuration; each session's ratio is to the mean of the "
             "unsplit loops just before and after it (this host's speed drifts by 10-30 % within seconds), the "
             "ratio column their median and range" if bracketed else ", each in a fresh process") +
            f". \"Middle half\": the rate between the first and the third quartile of the completions, the "
            f"pipeline's fill and drain left out. Single-thread time per paper layer on this host (ms): {times}.\n\n")
    text += table(["configuration", "requests/s", "vs unsplit (target 1.5x; range)", "middle half, requests/s", "completed (all runs)",
                   "UAVs computing", "layers computing at once", "hops a request"], rows)
    best = max(res["swarms"], key=lambda n: median_ratio(res["swarms"][n], base))
    ratio = median_ratio(res["swarms"][best], base)
    text += (f"\nBest: {best}, **{ratio:.2f}x** the unsplit model "
             f"({'meets' if ratio >= TARGET else 'misses'} the {TARGET}x target; two independent unsplit "
             f"processes reach {pair:.2f}x on these cores).\n")
    return text

