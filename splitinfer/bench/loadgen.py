"""``bench --loadgen``: MLPerf LoadGen (``mlcommons-loadgen``) issues the queries instead of the
built-in schedule, and the swarm places each one when it arrives (:mod:`splitinfer.runtime.online`).

One LoadGen test per planner and repeat, each with its own log folder
(``loadgen/<planner>-<repeat>/mlperf_log_summary.txt`` and ``mlperf_log_detail.txt``). The
system under test is the swarm: ``issue_queries`` hands the samples to the coordinator's loop,
which answers ``QuerySamplesComplete`` when the request has completed or failed (a failed
request is answered too, so LoadGen's run ends; the run folder's records say why it failed).

Time: LoadGen runs on the wall clock. Under time dilation F every modeled second lasts F wall
seconds, so LoadGen is told the modeled rate divided by F and the latency bound times F, and its
logs are in wall seconds (modeled = wall / F; the factor is in ``loadgen.json``). The bench
table's latencies are the records' (capture to decision, modeled seconds), like every other
bench run. LoadGen's schedule is seeded from the scenario's seed, the same for every planner.
"""
from __future__ import annotations

import json
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

from splitinfer.core.errors import UserError

#: the ``--loadgen-scenario`` names in LoadGen's terms
LOADGEN_SCENARIOS = {"single-stream": "SingleStream", "server": "Server", "offline": "Offline"}


def require_loadgen():
    """The ``mlperf_loadgen`` module, or a one-line error saying how to install it."""
    try:
        import mlperf_loadgen
    except ImportError:
        raise UserError("--loadgen needs MLPerf LoadGen: pip install 'splitinfer[loadgen]' "
                        "(the mlcommons-loadgen package)") from None
    return mlperf_loadgen


@dataclass(frozen=True)
class LoadGenPlan:
    """What one LoadGen test is asked for, in modeled terms (divided or stretched by F at start)."""

    scenario: str  # single-stream | server | offline
    queries: int  # min_query_count (LoadGen may issue more to fill the duration)
    duration_s: float  # min_duration, modeled seconds
    rate: float  # requests per modeled second for the whole swarm (server target, offline expected)
    bound_s: float  # server: the p99 latency bound, modeled seconds
    seed: int

    def settings(self, lg, dilation: float):
        st = lg.TestSettings()
        st.scenario = getattr(lg.TestScenario, LOADGEN_SCENARIOS[self.scenario])
        st.mode = lg.TestMode.PerformanceOnly
        st.min_query_count = int(self.queries)
        st.max_query_count = int(self.queries) if self.scenario != "server" else 0
        st.min_duration_ms = int(1000 * self.duration_s * dilation)
        wall_rate = self.rate / dilation
        if self.scenario == "server":
            st.server_target_qps = wall_rate
            st.server_target_latency_ns = int(self.bound_s * dilation * 1e9)
        elif self.scenario == "offline":
            st.offline_expected_qps = max(self.queries / max(self.duration_s * dilation, 1e-3) / 1.1, 1e-3)
        else:
            st.single_stream_expected_latency_ns = int(max(self.bound_s, 1e-3) * dilation * 1e9)
        for k, name in enumerate(("qsl_rng_seed", "sample_index_rng_seed", "schedule_rng_seed")):
            setattr(st, name, int(self.seed) * 1000 + 17 + k)
        return st


class LoadGenArrivals:
    """The coordinator's :class:`~splitinfer.runtime.online.Arrivals`, fed by a LoadGen test run in
    a thread of its own; its logs go to ``log_dir``."""

    def __init__(self, plan: LoadGenPlan, n_images: int, log_dir: Path) -> None:
        self.lg = require_loadgen()
        self.plan, self.n_images, self.log_dir = plan, max(n_images, 1), Path(log_dir)
        self.issued: queue.Queue = queue.Queue()
        self.thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.dilation = 1.0
        self.answered = {"completed": 0, "failed": 0}

    # --- the system under test, as LoadGen sees it (called from LoadGen's threads) ---------------
    def _issue(self, samples) -> None:
        for qs in samples:
            self.issued.put((int(qs.id), int(qs.index)))

    def _flush(self) -> None:
        pass

    # --- the coordinator's side ---------------------------------------------------------------
    def start(self, dilation: float) -> None:
        lg = self.lg
        self.dilation = float(dilation)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        settings = self.plan.settings(lg, self.dilation)
        out = lg.LogOutputSettings()
        out.outdir = str(self.log_dir)
        out.copy_summary_to_stdout = False
        log = lg.LogSettings()
        log.log_output = out
        log.enable_trace = False
        self._sut = lg.ConstructSUT(self._issue, self._flush)
        self._qsl = lg.ConstructQSL(self.n_images, self.n_images, lambda _: None, lambda _: None)

        def run() -> None:
            try:
                lg.StartTestWithLogSettings(self._sut, self._qsl, settings, log)
            except BaseException as exc:  # surfaced by finished() / close()
                self.error = exc

        self.thread = threading.Thread(target=run, name="loadgen", daemon=True)
        self.thread.start()

    def poll(self) -> list[tuple[int, int]]:
        out = []
        while True:
            try:
                out.append(self.issued.get_nowait())
            except queue.Empty:
                return out

    def complete(self, key: int, record) -> None:
        self.answered["completed" if record.status == "completed" else "failed"] += 1
        self.lg.QuerySamplesComplete([self.lg.QuerySampleResponse(key, 0, 0)])

    def finished(self) -> bool:
        return self.thread is not None and not self.thread.is_alive() and self.issued.empty()

    def close(self) -> dict:
        """Wait for the test's end, free LoadGen's objects, and return its summary as a dict."""
        if self.thread is not None:
            self.thread.join(timeout=30.0)
            self.lg.DestroyQSL(self._qsl)
            self.lg.DestroySUT(self._sut)
        if self.error is not None:
            raise UserError(f"LoadGen failed: {self.error}")
        summary = read_summary(self.log_dir / "mlperf_log_summary.txt")
        doc = {"log_dir": str(self.log_dir), "dilation": self.dilation, "plan": self.plan.__dict__,
               "answered": dict(self.answered), "summary": summary,
               "note": "LoadGen's latencies are wall seconds; modeled = wall / dilation"}
        (self.log_dir / "loadgen.json").write_text(json.dumps(doc, indent=1) + "\n")
        return doc


def read_summary(path: Path) -> dict:
    """``key : value`` lines of LoadGen's summary log (its result, rates, latency percentiles)."""
    out: dict[str, str] = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        key, sep, value = line.partition(" : ")
        if sep and key.strip() and not key.startswith(" "):
            out[key.strip()] = value.strip()
    return out
