"""``splitinfer bench --suite paper``: the paper's Figures 4-19 redone with this project's runs.

Every figure is one function (in :mod:`splitinfer.bench.paper`, one module per figure group)
that runs something (the real runtime on one LeNet swarm started once, planners on the shared
cost model, or short training runs), writes one PNG and one CSV, and returns what the paper claims, what we got and whether they agree. REPORT.md is
generated from those returns; nothing in it is typed by hand. ``--quick`` shrinks every run
(CI: a few minutes); what cannot be done honestly is listed as not done. ``--update RUN_DIR``
re-makes the ``--figures`` named into an earlier run folder and regenerates its REPORT.md from
the figures it held and the new ones, each naming the command that made it.

The paper's Table 2 bandwidth (1 kHz) makes one AlexNet hop take 16 minutes of modeled time;
figures whose latencies come from the cost model state their preset, and the runtime figures
use the default preset's real clock (20 MHz links).
"""
from __future__ import annotations

import dataclasses
import json
import sys
import time

from splitinfer.core.errors import UserError

from splitinfer.bench.paper.common import Ctx
from splitinfer.bench.paper.cost_figs import fig11, fig12, fig13
from splitinfer.bench.paper.qos_figs import fig14_15
from splitinfer.bench.paper.report_md import report_md
from splitinfer.bench.paper.reward_figs import fig08_reward
from splitinfer.bench.paper.runtime_figs import fig09_10, fig16
from splitinfer.bench.paper.respect_figs import fig08, fig17
from splitinfer.bench.paper.training_figs import fig04_07, fig18, fig19


#: cheap first; each entry: (function, figures it makes)
FIGURES = [(fig11, "11"), (fig12, "12"), (fig13, "13"), (fig09_10, "9, 10"), (fig16, "16"), (fig08, "8"),
           (fig08_reward, "8, why"),
           (fig17, "17"), (fig04_07, "4-7"), (fig18, "18"), (fig19, "19"), (fig14_15, "14, 15")]
#: figures the suite cannot make honestly, each with the reason (none at present)
NOT_DONE: dict[str, str] = {}


def merged(out, new: dict, made: list, remade: set[str]) -> tuple[dict, list]:
    """The earlier run's suite.json in ``out`` with the figures of ``made`` replacing theirs (same
    key, in the earlier order; new keys last) and an entry in its ``updates``; an earlier failure
    of a figure function in ``remade`` is replaced by this run's outcome."""
    from splitinfer.bench.paper.common import Figure

    import re

    old = json.loads((out / "suite.json").read_text())
    if "generated_at" not in old:  # a folder written before the stamp was kept: its report's header has it
        stamp = re.search(r" at (\d{4}-\d\d-\d\d \d\d:\d\d UTC), in ", (out / "REPORT.md").read_text())
        old["generated_at"] = stamp.group(1) if stamp else None
    for f in made:
        f.command = new["command"]
    by_key = {f.key: f for f in made}
    figures = [by_key.pop(d["key"], None) or Figure(**d) for d in old["figures"]] + list(by_key.values())
    update = {"command": new["command"], "figures": [f.key for f in made], "seconds": new["seconds"],
              "at": new["generated_at"]}
    doc = {**old, "figures": [dataclasses.asdict(f) for f in figures], "updates": [*old.get("updates", []), update],
           "failed": {**{k: v for k, v in old.get("failed", {}).items() if k not in remade}, **new["failed"]}}
    return doc, figures


def run_suite(args) -> int:
    from splitinfer.bench.report import command_line, make_run_dir

    quick = bool(args.quick)
    only = {k.strip() for k in (getattr(args, "figures", None) or "").split(",") if k.strip()}
    unknown = only - {fn.__name__ for fn, _ in FIGURES}
    if unknown:
        raise UserError(f"unknown figure {sorted(unknown)[0]!r}; choose from "
                        + ", ".join(fn.__name__ for fn, _ in FIGURES))
    update = getattr(args, "update", None)
    if update:
        from pathlib import Path

        out = Path(update)
        if not (out / "suite.json").is_file() or not only:
            raise UserError(f"--update needs a paper suite run folder ({out / 'suite.json'} missing) and --figures")
    else:
        out = make_run_dir(args.out, "paper-quick" if quick else "paper")
    ctx = Ctx(out, quick, args.seed or 0, command_line(),
              log=lambda t: print(f"suite: {t}", file=sys.stderr, flush=True))
    figures, failed = [], {}
    t0 = time.monotonic()
    try:
        for fn, label in FIGURES:
            if only and fn.__name__ not in only:
                continue
            ctx.say(f"{fn.__name__} (Fig. {label})")
            t = time.monotonic()
            try:
                made = fn(ctx)
            except UserError as exc:
                failed[fn.__name__] = str(exc)
                continue
            for f in made:
                f.seconds = time.monotonic() - t
            figures += made
    finally:
        if ctx.swarm is not None:
            startups = ctx.swarm.startups
            ctx.swarm.__exit__(None, None, None)
        else:
            startups = 0
    doc = {"command": ctx.command, "quick": quick, "seconds": time.monotonic() - t0, "swarm_startups": startups,
           "figures": [dataclasses.asdict(f) for f in figures], "failed": failed, "not_done": NOT_DONE,
           "generated_at": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    if update:
        doc, figures = merged(out, doc, figures, only)
    (out / "suite.json").write_text(json.dumps(doc, indent=1, default=str) + "\n")
    (out / "REPORT.md").write_text(report_md(figures, doc))
    if getattr(args, "json", False):
        print(json.dumps(doc, indent=1, default=str))
    else:
        for f in figures:
            print(f"{f.key:9} agree: {f.agree:7} {f.ours}")
        print(f"report: {out / 'REPORT.md'}")
    return 0 if not failed else 1
