"""PNG figures of a bench run: latency CDF per planner, shared bytes per planner, and per planner
the grid with its hot cells, every UAV's trajectory over the slots and the layers it ran."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot_module():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_figures(run_dir: Path, sessions: list, rows: list[dict], label: str, note: str = "") -> list[str]:
    """Write the three figures; returns their file names."""
    return [latency_cdf(run_dir / "latency_cdf.png", sessions, label, note),
            shared_bytes(run_dir / "shared_bytes.png", rows, note),
            grid_paths(run_dir / "grid.png", sessions)]


def latency_cdf(path: Path, sessions: list, label: str, note: str = "") -> str:
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6.4, 4))
    by: dict[str, list[float]] = {}
    for s in sessions:
        by.setdefault(s.planner, []).extend(r.measured_s for r in s.records if r.status == "completed")
    unit, scale = _unit(max((max(v) for v in by.values() if v), default=1.0))
    for name, vals in by.items():
        if vals:
            x = np.sort(np.array(vals)) * scale
            ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", label=f"{name} ({len(x)})")
    ax.set_xlabel(f"latency, capture to decision ({label}, {unit})")
    ax.set_ylabel("fraction of requests")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Latency distribution per planner" + (f"\n{note}" if note else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


def shared_bytes(path: Path, rows: list[dict], note: str = "") -> str:
    plt = pyplot_module()
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    names = [r["planner"] for r in rows]
    x = np.arange(len(names))
    ax.bar(x - 0.2, [r["shared_mb"] for r in rows], 0.4, label="measured (bytes sent)")
    ax.bar(x + 0.2, [r["shared_mb_predicted"] for r in rows], 0.4, label="cost model")
    ax.set_xticks(x, names)
    ax.set_ylabel("shared data per run (MB)")
    ax.legend(fontsize=8)
    ax.set_title("Data shared between UAVs" + (f"\n{note}" if note else ""), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path.name


def grid_paths(path: Path, sessions: list) -> str:
    """One panel per planner (first repeat): hot cells, trajectories over slots, layers per UAV."""
    plt = pyplot_module()
    first = {}
    for s in sessions:
        first.setdefault(s.planner, s)
    panels = list(first.values())
    n = max(len(panels), 1)
    cols = min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.4 * rows), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    for ax, s in zip(axes.flat, panels):
        if not s.slots:
            ax.axis("off")
            continue
        state0 = s.slots[0][0]
        g = state0.scenario.grid
        for h in state0.hot_cells:
            r, c = divmod(h, g.cols)
            ax.add_patch(plt.Rectangle((c - 0.5, r - 0.5), 1, 1, color="tab:orange", alpha=0.35))
        layers: dict[int, set[int]] = {u.uav_id: set() for u in state0.uavs}
        for _, plan in s.slots:
            for route in plan.routes.values():
                for j, u in enumerate(route, start=1):
                    layers.setdefault(u, set()).add(j)
        for k, u in enumerate(sorted(layers)):
            cells = [state0.positions()[u]] + [plan.positions[u] for _, plan in s.slots if u in plan.positions]
            rc = np.array([divmod(c, g.cols) for c in cells], dtype=float)
            jitter = (k - len(layers) / 2) * 0.05
            color = f"C{k % 10}"
            ax.plot(rc[:, 1] + jitter, rc[:, 0] + jitter, "-o", color=color, ms=3, lw=1.2, alpha=0.9)
            ax.plot(rc[-1, 1] + jitter, rc[-1, 0] + jitter, "s", color=color, ms=8)
            held = _ranges(sorted(layers[u]))
            ax.annotate(f"U{u}: {held or 'idle'}", (rc[-1, 1], rc[-1, 0]), textcoords="offset points",
                        xytext=(4, 6), fontsize=7, color=color)
        ax.set_xlim(-0.5, g.cols - 0.5)
        ax.set_ylim(g.rows - 0.5, -0.5)
        ax.set_xticks(range(g.cols))
        ax.set_yticks(range(g.rows))
        ax.grid(alpha=0.3)
        ax.set_aspect("equal")
        ax.set_title(f"{s.planner}: {len(s.slots)} slots", fontsize=9)
    fig.suptitle("Hot cells (orange), UAV trajectories over slots (square: last cell), layers each UAV ran",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _ranges(js: list[int]) -> str:
    """[1, 2, 3, 5] -> 'L1-3,5'."""
    if not js:
        return ""
    out, start, prev = [], js[0], js[0]
    for j in js[1:] + [None]:
        if j is not None and j == prev + 1:
            prev = j
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if j is not None:
            start = prev = j
    return "L" + ",".join(out)


def _unit(vmax: float) -> tuple[str, float]:
    return ("ms", 1e3) if vmax < 2 else ("s", 1.0)
