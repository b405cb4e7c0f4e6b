"""One progress bar per training phase on stderr, with honest counts.

``update(phase, done, total)`` is the callback :func:`planner.training.rl.train` and
``evaluate_policy_env`` call: "imitation" (expert slots), "cloning" (total None: no count to
give), "ppo" (environment steps, SB3 rounds up to whole rollouts), "baselines" (the figure's
planner slots), "evaluation" (episodes). A
finished phase keeps its bar, showing its count and time. On a pipe or a file: one line per
phase when it starts and when it ends.
"""
from __future__ import annotations

import time

LABELS = {"imitation": "imitation: expert slots", "cloning": "imitation: cloning the expert",
          "ppo": "PPO: environment steps", "baselines": "figure: greedy/random baseline slots",
          "evaluation": "evaluation: episodes"}


class PhaseBars:
    def __init__(self) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.progress = None
        self.tasks: dict[str, int] = {}
        self.current: str | None = None
        self.started = 0.0
        self.last: tuple = ()
        self.prefix = ""

    def __enter__(self) -> "PhaseBars":
        if self.console.is_terminal:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.progress = Progress(TextColumn("{task.description:<34}"), BarColumn(), MofNCompleteColumn(),
                                     TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn(),
                                     console=self.console)
            self.progress.start()
        return self

    def __exit__(self, *exc) -> None:
        self._finish()
        if self.progress is not None:
            self.progress.stop()

    def next_pass(self, label: str) -> None:
        """A second run of a phase (e.g. evaluation again, served with masks) gets its own bar."""
        self._finish()
        self.prefix = label

    def _finish(self) -> None:
        if self.current is None:
            return
        if self.progress is not None:
            task = self.tasks[self.current]
            t = self.progress.tasks[task]
            if t.total is None:
                self.progress.update(task, total=1, completed=1)
            self.progress.stop_task(task)
        else:
            done, total = self.last
            count = f"{done:,}/{total:,} " if total else ""
            self.console.print(f"{self.label(self.current)}: done, {count}in {time.monotonic() - self.started:.0f} s",
                               highlight=False)
        self.current = None

    def label(self, phase: str) -> str:
        return self.prefix if phase == "evaluation" and self.prefix else LABELS.get(phase, phase)

    def update(self, phase: str, done: int, total: int | None) -> None:
        key = self.label(phase)
        if phase != self.current:
            self._finish()
            self.current, self.started = phase, time.monotonic()
            if self.progress is not None:
                self.tasks[phase] = self.progress.add_task(key, total=total)
            else:
                self.console.print(f"{key}: started" + (f", {total:,} to go" if total else ""), highlight=False)
        self.last = (done, total)
        if self.progress is not None:
            self.progress.update(self.tasks[phase], completed=done, total=total)
