"""The head-to-head table, and the run folder: resolved config, exact command, per-request JSON
lines, a CSV summary (rl-baselines3-zoo's habit: every figure traces back to its command)."""
from __future__ import annotations

import csv
import json
import os
import shlex
import sys
import time
from pathlib import Path

from splitinfer.core.errors import UserError
from splitinfer.core.report import percent

#: CSV columns of the summary, in order (every key of a planner row that is a plain value, and the
#: fields of a learned planner's ``policy``: :func:`planner.policy.files.file_history`)
CSV_COLUMNS = ("planner", "repeats", "requests", "completed", "failed", "plans_refused", "measured_p50_s",
               "measured_p90_s", "measured_p95_s", "measured_p99_s", "predicted_p50_s", "predicted_p90_s",
               "predicted_p95_s", "predicted_p99_s", "measured_mean_s", "mean_ci95_s", "predicted_mean_s",
               "ratio_median", "ratio_p50", "ratio_p90", "shared_mb", "shared_mb_predicted", "respect_requests",
               "respect_steps", "hot_coverage", "decision_ms_per_slot", "decision_ms_max", "slot_ms", "fits_slot",
               "throughput_per_s", "matches_reference", "overruns", "late_transfers", "sustained",
               "latency_bound_s", "peak_rate_per_s", "policy_file", "policy_algo", "policy_imitation",
               "policy_ppo_steps", "policy_train_s")


def command_line(argv: list[str] | None = None) -> str:
    return "splitinfer " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))


def make_run_dir(parent: str | Path, net: str, name: str | None = None) -> Path:
    """``parent/<UTC time>-<net>/``, made now so an unwritable place fails before the work."""
    parent = Path(parent)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    path = parent / (name or f"{stamp}-{net}")
    k = 1
    while path.exists():
        k += 1
        path = parent / f"{name or f'{stamp}-{net}'}-{k}"
    try:
        path.mkdir(parents=True)
    except OSError as exc:
        raise UserError(f"--out: cannot create {path}: {exc.strerror}") from None
    return path


def write_run(run_dir: Path, config: dict, command: str, sessions: list, rows: list[dict], verdict: str,
              extra: dict | None = None) -> dict:
    """Write the run folder; returns the summary document (what ``--json`` prints)."""
    (run_dir / "command.txt").write_text(command + "\n")
    (run_dir / "config.json").write_text(json.dumps(config, indent=1) + "\n")
    with open(run_dir / "requests.jsonl", "w") as fh:
        for s in sessions:
            for r in s.records:
                fh.write(json.dumps({"planner": s.planner, "repeat": s.repeat, **r.to_json()}) + "\n")
    with open(run_dir / "slots.jsonl", "w") as fh:
        for s in sessions:
            for state, plan in s.slots:
                fh.write(json.dumps({"planner": s.planner, "repeat": s.repeat, "slot": state.slot,
                                     "positions": {str(k): v for k, v in plan.positions.items()},
                                     "routes": {str(k): list(v) for k, v in plan.routes.items()},
                                     "decision_s": plan.decision_s, "hot_cells": list(state.hot_cells)}) + "\n")
    with open(run_dir / "sessions.jsonl", "w") as fh:
        for s in sessions:
            fh.write(json.dumps({"planner": s.planner, "repeat": s.repeat, **s.extra}) + "\n")
    write_csv(run_dir / "summary.csv", rows)
    doc = {"command": command, "run_dir": str(run_dir), "verdict": verdict, "planners": rows, **(extra or {})}
    (run_dir / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    (run_dir / "table.txt").write_text(table_text(rows, config, verdict))
    return doc


def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            r = {**r, **{f"policy_{k}": v for k, v in (r.get("policy") or {}).items()}}
            w.writerow(["" if r.get(c) is None else r.get(c) for c in CSV_COLUMNS])


def _ms(v) -> str:
    return "-" if v is None else (f"{v * 1e3:.2f}" if v < 10 else f"{v * 1e3:.0f}")


def table_rows(rows: list[dict]) -> tuple[list[str], list[list[str]]]:
    headers = ["planner", "done/failed", "p50 ms", "p90 ms", "p99 ms", "pred p50", "pred p90", "pred p99",
               "meas/pred", "mean ms +-95%", "shared MB", "respect", "hot cells", "decide ms/slot", "fits slot"]
    out = []
    for r in rows:
        ci = r["mean_ci95_s"]
        mean = _ms(r["measured_mean_s"]) + ("" if ci is None else f" +-{_ms(ci)}")
        out.append([r["planner"], f"{r['completed']}/{r['failed']}", _ms(r["measured_p50_s"]),
                    _ms(r["measured_p90_s"]), _ms(r["measured_p99_s"]), _ms(r["predicted_p50_s"]),
                    _ms(r["predicted_p90_s"]), _ms(r["predicted_p99_s"]),
                    "-" if r["ratio_median"] is None else f"{r['ratio_median']:.3f}", mean, f"{r['shared_mb']:.2f}",
                    percent(r["respect_requests"]), percent(r["hot_coverage"]),
                    "-" if r["decision_ms_per_slot"] is None else f"{r['decision_ms_per_slot']:.3g}",
                    ("yes" if r["fits_slot"] else "no") + f" ({r['slot_ms']:.0f} ms)"])
    return headers, out


def title(config: dict) -> str:
    sc = config["scenario"]
    load = config.get("host_load_1min")  # measured latencies depend on how busy the host was
    busy = f", host load {load[0]:g}-{load[1]:g} (1-min average, {os.cpu_count()} cores)" if load else ""
    return (f"splitinfer bench: {sc['net']}, {sc['uavs']} UAVs, {config['schedule']}, {config['repeats']} repeat(s), "
            f"preset {sc['preset']}, clock {sc['clock']} (figures {config['figures']}), seed {sc['seed']}{busy}")


def table_text(rows: list[dict], config: dict, verdict: str) -> str:
    """The table as plain text (what table.txt and the README hold)."""
    import io

    from splitinfer.core.report import print_table

    buf = io.StringIO()
    headers, body = table_rows(rows)
    print_table(title(config), headers, body, file=buf)
    refused = "".join(f"{r['planner']}: {r['plans_refused']} slot plan(s) refused; what arrived in those slots "
                      "failed with the reason (requests.jsonl)\n" for r in rows if r.get("plans_refused"))
    return buf.getvalue() + refused + verdict + "\n"


def markdown_table(rows: list[dict]) -> str:
    headers, body = table_rows(rows)
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines) + "\n"
