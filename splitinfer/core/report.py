"""Small presentation helpers shared by every command (tables to stdout, sizes for people)."""
from __future__ import annotations

from typing import Sequence


def human_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if abs(n) < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} GB"


def percent(v: float | None, signed: bool = False) -> str:
    """A fraction for people: "42 %", or "+4.2 %" for a gap (signed); "-" where there is none."""
    if v is None:
        return "-"
    return f"{100 * v:+.1f} %" if signed else f"{100 * v:.0f} %"


def print_table(title: str, headers: Sequence[str], rows: Sequence[Sequence[str]], file=None) -> None:
    """A rich table when stdout is a terminal, plain aligned text otherwise (pipes, tests)."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_lines=False)
    for i, h in enumerate(headers):
        table.add_column(h, justify="left" if i < 2 else "right")
    for row in rows:
        table.add_row(*row)
    Console(file=file, width=max(120, sum(len(h) for h in headers) + 40)).print(table)
