"""Live progress on stderr: start-up, per-UAV activity, requests done (a :class:`Hooks` object)."""
from __future__ import annotations

import time

from splitinfer.runtime.hooks import Hooks
from splitinfer.runtime.records import RequestRecord


class RichProgress(Hooks):
    """A live table on a terminal; plain one-line updates when stderr is a pipe or a file."""

    def __init__(self, n_uavs: int, n_requests: int, devices: list[str]) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.n_requests = n_requests
        self.uavs = {u: {"device": devices[u], "state": "-", "detail": "", "layers": 0, "sent": 0, "recv": 0,
                         "jobs": 0} for u in range(n_uavs)}
        self.done = self.failed = 0
        self.slot_text = "-"
        self.text = ""
        self.t0 = time.monotonic()
        self.live = None
        if self.console.is_terminal:
            from rich.live import Live

            self.live = Live(self._render(), console=self.console, refresh_per_second=4, transient=False)
            self.live.start()

    def _render(self):
        from rich.table import Table

        from splitinfer.core.report import human_bytes

        table = Table(title=f"[{time.monotonic() - self.t0:5.1f} s] {self.text}", title_justify="left")
        details = any(d["detail"] for d in self.uavs.values())  # no empty column
        for h in ("UAV", "device", "state", "jobs", "layers", "sent", "received") + (("detail",) if details else ()):
            table.add_column(h, justify="right" if h in ("jobs", "layers", "sent", "received") else "left")
        for u, d in self.uavs.items():
            row = [str(u), d["device"], d["state"], str(d["jobs"]), str(d["layers"]), human_bytes(d["sent"]),
                   human_bytes(d["recv"])]
            table.add_row(*row, *([d["detail"][:60]] if details else []))
        table.caption = (f"slot {self.slot_text}   requests {self.done + self.failed}/{self.n_requests} done"
                         f" ({self.failed} failed)")
        return table

    def _update(self, line: str | None = None) -> None:
        if self.live is not None:
            self.live.update(self._render())
        elif line:
            self.console.print(line, highlight=False)

    def phase(self, text: str) -> None:
        self.text = text
        self._update(f"[{time.monotonic() - self.t0:5.1f} s] {text}")

    def worker(self, uav: int, state: str, detail: str = "") -> None:
        d = self.uavs.get(uav)
        if d is None:
            return
        d["state"] = state
        d["detail"] = detail
        # one line per UAV event: its liveliness token ("alive", no detail) is followed by its
        # hello ("alive", pid and host), so only the hello gets a line
        quiet = state in ("ready", "stopped") or (state == "alive" and not detail)
        line = f"[{time.monotonic() - self.t0:5.1f} s] UAV {uav}: {state}" + (f" {detail}" if detail else "")
        self._update(None if quiet else line)

    def slot(self, slot: int, n_slots: int, n_requests: int) -> None:
        self.slot_text = f"{slot + 1}/{n_slots}"
        self._update(f"[{time.monotonic() - self.t0:5.1f} s] slot {slot + 1}/{n_slots}: {n_requests} requests "
                     f"({self.done + self.failed}/{self.n_requests} done so far)")

    def request(self, rec: RequestRecord) -> None:
        if rec.status == "completed":
            self.done += 1
            for h in rec.hops:
                if h.get("k") == "cpu" and h["uav"] in self.uavs:
                    self.uavs[h["uav"]]["jobs"] += 1
                    self.uavs[h["uav"]]["layers"] += len(h["layers"])
                elif h.get("k") == "tx":
                    if h["from"] in self.uavs:
                        self.uavs[h["from"]]["sent"] += h.get("bytes_sent", 0)
                    if h["to"] in self.uavs:
                        self.uavs[h["to"]]["recv"] += h.get("bytes_received", 0)
        else:
            self.failed += 1
        self._update(None if rec.status == "completed" else f"request {rec.id} failed: {rec.reason}")

    def close(self) -> None:
        if self.live is not None:
            self.live.update(self._render())
            self.live.stop()
            self.live = None
