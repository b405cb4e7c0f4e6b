"""What every figure function of the paper suite returns (:class:`Figure`), the suite's context
(:class:`Ctx`), and the CSV, PNG and scenario helpers the figure groups share."""
from __future__ import annotations

import csv
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

from splitinfer.core.config import Scenario

from splitinfer.bench.figures import pyplot_module


@dataclass
class Figure:
    key: str  # "fig08"
    title: str
    paper: str  # the paper's claim
    ours: str  # what our runs gave
    agree: str  # "yes" | "no" | "partly" | "n/a"
    backend: str  # what produced the numbers
    files: list[str] = field(default_factory=list)
    notes: str = ""
    data: dict = field(default_factory=dict)  # numbers for tests and the JSON summary
    seconds: float = 0.0  # wall time of the runs behind it
    command: str = ""  # the command that made it, where a report mixes runs (--update)


@dataclass
class Ctx:
    out: Path
    quick: bool
    seed: int
    command: str
    swarm: object = None  # a SwarmBench on LeNet, 5 UAVs, opened on first use
    log: object = None
    runs: dict = field(default_factory=dict)  # the paper MDP's training runs, shared by figures (rl_runs)

    def say(self, text: str) -> None:
        if self.log:
            self.log(text)


def figure_csv(ctx: Ctx, name: str, header: list[str], rows: list[list]) -> str:
    with open(ctx.out / name, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return name


_NOTE_PT = 7


def save_figure(fig, ctx: Ctx, name: str, note: str = "") -> str:
    bottom = 0.0
    if note:
        # Wrapped until it fits the figure's width, so a long note is never cut off at the right
        # edge; the axes give up one line's height per line of the note.
        width_chars = int(fig.get_figwidth() * 72 / (_NOTE_PT * 0.5))
        text = fig.text(0.01, 0.005, note, fontsize=_NOTE_PT, color="dimgray", va="bottom")
        while True:
            lines = textwrap.wrap(note, width_chars)
            text.set_text("\n".join(lines))
            if text.get_window_extent().x1 <= 0.99 * fig.bbox.x1 or width_chars <= 20:
                break
            width_chars = int(width_chars * 0.9)
        bottom = len(lines) * _NOTE_PT * 1.25 / 72 / fig.get_figheight() + 0.01
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(ctx.out / name, dpi=110)
    pyplot_module().close(fig)
    return name


def make_scenario(**over) -> Scenario:
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario("default", overrides=over)


def steps_for(ctx: Ctx, full: int) -> int:
    return 768 if ctx.quick else full


def episodes_for(ctx: Ctx, full: int = 200) -> int:
    return 10 if ctx.quick else full


def trained_line(name: str, scenario: Scenario) -> str:
    """What trained the policy learned planner ``name`` serves on ``scenario`` (its file and
    history: imitation rounds, PPO steps, wall time), or that it serves none."""
    from planner.planners.registry import make_planner
    from planner.policy.files import served_history, served_line

    h = served_history(make_planner(name, scenario))
    return served_line(name, h) if h else f"{name}: no policy file"
