"""Progress of a bench run on stderr: a rich bar over planners x requests (a runtime ``Hooks``)."""
from __future__ import annotations

from splitinfer.runtime.hooks import Hooks


class BenchProgress(Hooks):
    def __init__(self, total: int, quiet: bool = False) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.console = Console(stderr=True)
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            console=self.console, transient=False, disable=quiet)
        self.task = self.bar.add_task("starting the swarm", total=total)
        self.bar.start()
        self.planner = ""

    def phase(self, text: str) -> None:
        self.bar.update(self.task, description=(f"{self.planner}: " if self.planner else "") + text[:70])
        if not self.console.is_terminal:
            self.console.print(f"bench: {text}", highlight=False)

    def begin(self, planner: str, repeat: int) -> None:
        self.planner = f"{planner} (repeat {repeat + 1})" if repeat else planner
        self.bar.update(self.task, description=self.planner)

    def total(self, n: int) -> None:
        self.bar.update(self.task, total=n)

    def grow(self, n: int) -> None:
        """More requests to come than announced (find-peak's probes)."""
        self.bar.update(self.task, total=(self.bar.tasks[0].total or 0) + n)

    def request(self, record) -> None:
        self.bar.advance(self.task)

    def close(self) -> None:
        self.bar.stop()
