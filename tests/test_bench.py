"""splitinfer bench: LoadGen schedules, the per-planner metrics, one swarm serving every planner,
and the paper suite's figures coming from runs."""
from __future__ import annotations

import csv
import json

import pytest

from conftest import cli


def _scenario(**over):
    from splitinfer.core.config import resolve_scenario

    return resolve_scenario("default", overrides={"net": "lenet", "uavs": 3, **over})


def test_schedules_are_seeded_and_independent_of_the_planner():
    from splitinfer.bench.scenarios import make_schedule

    s = _scenario(requests=12, slots=3, seed=4)
    a = make_schedule(s, "server", 50, rate=400.0)
    assert a == make_schedule(s, "server", 50, rate=400.0)  # a pure function of the scenario and seed
    assert a.requests != make_schedule(_scenario(requests=12, slots=3, seed=5), "server", 50, rate=400.0).requests
    assert a.issue == "at_offset" and all(0 <= r.offset_s < s.slot_s for r in a.requests)
    offline = make_schedule(s, "offline", 50)
    assert len(offline.requests) == 12 and {r.offset_s for r in offline.requests} == {0.0}
    assert [sum(r.slot == k for r in offline.requests) for k in range(3)] == [4, 4, 4]
    single = make_schedule(s, "single-stream", 50)
    assert single.issue == "on_completion" and len(single.requests) == 12


def test_server_arrivals_are_poisson_at_the_rate():
    import numpy as np

    from splitinfer.bench.scenarios import make_schedule

    s = _scenario(slots=50, slot_s=1.0, seed=1)
    reqs = make_schedule(s, "server", 10, rate=20.0).requests
    t = np.array([r.slot + r.offset_s for r in reqs])
    assert 900 < len(t) < 1100  # 20/s over 50 s
    gaps = np.diff(t)
    assert abs(gaps.mean() - 0.05) < 0.005 and abs(gaps.std() / gaps.mean() - 1) < 0.1  # exponential: cv = 1


def test_bad_bench_input_is_one_line_and_exit_2(tmp_path, capsys):
    from splitinfer.cli import main

    for args in (["--planners", "greedy,nosuch"], ["--loadgen-scenario", "offline", "--rate", "3"],
                 ["--find-peak", "--loadgen-scenario", "offline"], ["--repeats", "0"], ["--quick"],
                 ["--suite", "paper", "--figures", "fig99"], ["--net", "vgg16", "--planners", "ppo", "--uavs", "21"],
                 ["--loadgen", "--find-peak"], ["--loadgen", "--preset", "paper"]):  # the any-swarm policies cover 3-20 UAVs
        try:
            code = main(["bench", "--net", "lenet", "--out", str(tmp_path), *args])
        except SystemExit as exc:  # argparse's own refusals
            code = exc.code
        assert code == 2, args
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (args, err)
    assert not any(tmp_path.iterdir())  # refused before a run folder or a swarm


def test_loadgen_missing_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    import sys

    from splitinfer.cli import main

    monkeypatch.setitem(sys.modules, "mlperf_loadgen", None)  # as if mlcommons-loadgen were not installed
    assert main(["bench", "--net", "lenet", "--loadgen", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'splitinfer[loadgen]'" in err
    assert not any(tmp_path.iterdir())


def test_confidence_interval_and_verdict():
    from splitinfer.bench.metrics import mean_ci, verdict

    m, h = mean_ci([1.0, 1.2, 0.8])
    assert m == pytest.approx(1.0) and h == pytest.approx(4.303 * 0.2 / 3 ** 0.5, rel=1e-3)
    assert mean_ci([2.0]) == (2.0, None)
    rows = [{"planner": "a", "completed": 3, "failed": 0, "measured_mean_s": 1.0, "mean_ci95_s": 0.01,
             "decision_ms_max": 1.0, "fits_slot": True, "respect_requests": 1.0},
            {"planner": "b", "completed": 3, "failed": 0, "measured_mean_s": 1.5, "mean_ci95_s": 0.01,
             "decision_ms_max": 1.0, "fits_slot": True, "respect_requests": 1.0}]
    text = verdict(rows)
    assert "a is best" in text and "33.3 % below b" in text and "beyond run-to-run noise" in text
    rows[1]["mean_ci95_s"] = 0.6
    assert "within run-to-run noise" in verdict(rows)


def test_qos_term_shapes_replace_only_the_hot_cell_reward():
    import numpy as np

    from planner.training.paper_env import PaperEnv
    from splitinfer.bench.qos_rewards import QosTerm, demand_served

    s = _scenario(uavs=3, requests=2, slots=1, n_hot_cells=2)
    rng = np.random.default_rng(0)
    for shape in ("paper", "linear", "sigmoid"):
        env = QosTerm(PaperEnv(s, s_f=2.0 if shape == "paper" else 0.0), shape, 2.0)
        bare = PaperEnv(s, s_f=2.0 if shape == "paper" else 0.0)
        env.reset(seed=3)
        bare.reset(seed=3)
        extra, done = 0.0, False
        while not done:
            a = [int(rng.integers(2)), int(rng.integers(bare.n_cells))]
            _, r, done, _, info = env.step(a)
            _, r0, _, _, info0 = bare.step(a)
            extra += r - r0
        assert "hot_fraction" in info
        if shape == "paper":  # the env's own term, reported, nothing added
            assert extra == 0.0 and info["qos_return"] >= 0.0
        else:  # the baseline's total for the cells covered, and nothing else changed
            k = round(info["hot_fraction"] * 2)
            assert extra == pytest.approx(info["qos_return"]) == pytest.approx(2.0 * demand_served(shape, k, 2))
    assert demand_served("sigmoid", 1, 4) < demand_served("linear", 1, 4) and demand_served("sigmoid", 4, 4) == 1.0


def test_reward_per_request_pays_nothing_where_every_request_breaks_a_constraint():
    """Never allocating and never moving (every UAV asks for cell 0) breaks every request yet
    keeps most steps legal: the paper's reward pays it most of its steps, ours per legal request
    pays it nothing. A policy that breaks nothing (random among the masks' actions) earns the same
    under both."""
    import numpy as np

    from planner.evaluation.respect import respect
    from planner.training.paper_env import PaperEnv

    s = _scenario(uavs=3, requests=3, slots=1, n_hot_cells=1)

    def episode(reward: str, policy: str) -> tuple[float, int, object]:
        env = PaperEnv(s, masked=policy == "legal", s_f=0.0, reward=reward)
        env.reset(seed=5)
        rng = np.random.default_rng(1)
        total, done, steps = 0.0, False, 0
        while not done:
            m = env.action_masks()
            action = [0, 0] if policy == "never" else [rng.choice(np.flatnonzero(m[:2])), rng.choice(np.flatnonzero(m[2:]))]
            _, r, done, _, _ = env.step(action)
            total, steps = total + r, steps + 1
        return total, steps, respect(env.state, env.plan())

    paper, steps, rs = episode("paper", "never")
    assert rs.requests_ok == 0 and rs.requests == 3  # every request breaks a constraint
    assert paper > 0.5 * steps  # the paper's reward pays most of its steps
    for ours in ("request", "layer"):  # ours pays nothing (no allocation: no latency term either)
        assert episode(ours, "never")[0] == 0.0, ours
    legal_paper, _, rs = episode("paper", "legal")
    assert rs.requests_ok == rs.requests == 3
    for ours in ("request", "layer"):
        assert episode(ours, "legal")[0] == pytest.approx(legal_paper), ours
    with pytest.raises(ValueError):
        PaperEnv(s, reward="steps")


def test_two_planners_share_one_swarm_and_the_json_parses(tmp_path):
    r = cli("bench", "--net", "lenet", "--uavs", "3", "--planners", "greedy,random", "--requests", "6",
            "--slots", "2", "--slot-s", "0.02", "--seed", "2", "--loadgen-scenario", "offline", "--json", "--out", str(tmp_path),
            timeout=480)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    assert doc["startups"] == 1
    rows = {p["planner"]: p for p in doc["planners"]}
    assert set(rows) == {"greedy", "random"}
    assert all(p["completed"] == 6 and p["failed"] == 0 for p in rows.values())
    run_dir = tmp_path / next(p.name for p in tmp_path.iterdir())
    sessions = [json.loads(line) for line in (run_dir / "sessions.jsonl").read_text().splitlines()]
    assert [s["planner"] for s in sessions] == ["greedy", "random"]
    # the same worker processes served both planners ...
    assert sessions[0]["worker_pids"] == sessions[1]["worker_pids"] and len(set(sessions[0]["worker_pids"])) == 3
    assert sessions[0]["run_id"] != sessions[1]["run_id"]
    # ... and were reset between them: in the second session's first slot every held layer was loaded afresh
    first = sessions[1]["slot_ready"][0]
    assert first and all(sorted(v["fresh"]) == sorted(v["hold"]) for v in first.values())
    lines = (run_dir / "requests.jsonl").read_text().splitlines()
    assert len(lines) == 12 and {json.loads(x)["planner"] for x in lines} == {"greedy", "random"}
    with open(run_dir / "summary.csv") as fh:
        assert [row["planner"] for row in csv.DictReader(fh)] == ["greedy", "random"]
    for name in ("command.txt", "config.json", "latency_cdf.png", "shared_bytes.png", "grid.png", "table.txt"):
        assert (run_dir / name).stat().st_size > 0, name
    assert "bench" in (run_dir / "command.txt").read_text()


def test_online_placement_takes_the_reservation_the_live_queues_finish_first():
    from splitinfer.core.costs import net_profile
    from splitinfer.core.latency import QueueTracker
    from splitinfer.runtime.online import forecast, soonest

    s = _scenario()
    prof = net_profile("lenet")
    e = {0: 560e6, 1: 560e6, 2: 256e6}
    rates = lambda i, k: 1e9  # noqa: E731  (a 12 kB input crosses in 0.1 ms; a LeNet takes 1.2 ms)
    L = prof.n_layers
    reservations = [(0,) * L, (1,) * L, (2,) * L]
    q = QueueTracker(prof, [0, 1, 2])
    assert soonest(q, reservations, range(3), 0, 0.0, rates, e) == 0  # idle swarm: stay on the camera UAV
    holder, ready = 0, 0.0
    for j in range(1, L + 1):  # a request placed before it keeps UAV 0 busy
        ready = q.place(holder, ready, 0, j, rates, e[0])
        holder = 0
    assert soonest(q, reservations, range(3), 0, 0.0, rates, e) == 1  # the fast free UAV beats waiting
    assert soonest(q, reservations, [0, 2], 0, 0.0, rates, e) in (0, 2)
    ahead = forecast(3, [0, 2], 2.6, s.slot_s)
    assert [r.source for r in ahead] == [0, 2, 0] and all(r.request_id < 0 and r.slot == 3 for r in ahead)


def test_loadgen_issues_the_queries_and_its_logs_are_kept(tmp_path):
    pytest.importorskip("mlperf_loadgen")
    r = cli("bench", "--net", "lenet", "--uavs", "3", "--planners", "greedy", "--requests", "10", "--slots", "2",
            "--slot-s", "0.02", "--seed", "1", "--loadgen-scenario", "server", "--loadgen", "--json", "--out", str(tmp_path),
            timeout=480)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads(r.stdout)
    run_dir = tmp_path / next(p.name for p in tmp_path.iterdir())
    logs = run_dir / "loadgen" / "greedy-0"
    summary = (logs / "mlperf_log_summary.txt").read_text()
    detail = (logs / "mlperf_log_detail.txt").read_text()
    assert "Scenario : Server" in summary and "Result is" in summary
    issued = int(detail.split('"key": "result_query_count", "value": ')[1].split(",")[0].split("}")[0])
    assert issued >= 10  # at least --requests queries: LoadGen, not our schedule, decided how many
    row = doc["planners"][0]
    assert row["completed"] == issued and row["failed"] == 0  # every query LoadGen issued became a request
    assert len((run_dir / "requests.jsonl").read_text().splitlines()) == issued
    lg = json.loads((logs / "loadgen.json").read_text())
    assert lg["answered"] == {"completed": issued, "failed": 0} and lg["summary"]["Scenario"] == "Server"
    session = json.loads((run_dir / "sessions.jsonl").read_text().splitlines()[0])
    assert session["loadgen"]["log_dir"] == str(logs)


def test_paper_suite_quick_makes_every_figure_from_runs(tmp_path):
    r = cli("bench", "--suite", "paper", "--quick", "--json", "--out", str(tmp_path), timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads(r.stdout)
    run_dir = next(tmp_path.iterdir())
    figs = {f["key"]: f for f in doc["figures"]}
    assert {"fig04-06", "fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14", "fig15", "fig16",
            "fig17", "fig18", "fig19"} <= set(figs)
    for f in figs.values():
        assert f["files"] and all((run_dir / x).stat().st_size > 0 for x in f["files"]), f["key"]
        assert any(x.endswith(".png") for x in f["files"]) and any(x.endswith(".csv") for x in f["files"])
    report = (run_dir / "REPORT.md").read_text()
    assert all(f"## {k}:" in report for k in figs) and "## Not done" in report
    assert doc["swarm_startups"] == 1  # the runtime figures shared one swarm
    # numbers come from runs: latency grows with requests, unmasked agents respect fewer than masked
    d9 = figs["fig09"]["data"]
    assert d9["counts"] == [1, 4, 8] and d9["ppo_pred"][0] < d9["ppo_pred"][-1] and d9["ppo_meas"][0] < d9["ppo_meas"][-1]
    for net, v in figs["fig08"]["data"].items():  # the paper's reward and ours, each trained, beside the masked agent
        assert v["masked"]["respect_requests"] == 1.0 > v["paper"]["respect_requests"], net
        assert v["paper"]["respect_steps"] < 1.0 and v["ours"]["steps"] == v["paper"]["steps"] > 0
    d11 = figs["fig11"]["data"]["total"]
    assert d11["rpi-256/20/greedy"] > d11["rpi-560/20/greedy"] > d11["rpi-560/10/greedy"]
    d14 = figs["fig14"]["data"]  # at S_f = 0 no QoS term is left, so the baselines share ours there
    assert set(d14["baselines"]) == {"linear", "sigmoid"} and d14["baselines"]["linear"]["0.0"] == d14["coverage"]["0.0"]
    assert figs["fig15"]["data"]["episodes"] >= 1 and figs["fig15"]["data"]["covered"][1] is not None
    with open(run_dir / "fig09_10_requests.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 6  # 3 request counts x 2 planners, each a session on the swarm


def test_find_peak_reports_the_fidelity_of_every_probe_and_of_the_peak():
    """Each probe of the peak search says how far measured strayed from predicted (median, p95 of
    the per-request ratio), the predicted p99 beside the measured one and the dilation it ran at;
    ``at_peak`` is the probe of the rate the search settled on. A fake swarm whose measured latency
    grows with the rate stands in for the runtime."""
    from splitinfer.bench.metrics import Session
    from splitinfer.bench.runner import BenchConfig, find_peak, validate_planners
    from splitinfer.runtime.records import RequestRecord, summarize

    s = _scenario(requests=8, slots=2, slot_s=0.01, seed=3)
    conf = BenchConfig(s, ("greedy",), schedule="server", find_peak=True)

    class FakeBench:
        n_images = 10

        def __init__(self):
            self.rates = []

        def session(self, name, planner, schedule, repeat=0, extra_requests=False, scenario=None):
            rate = schedule.rate
            self.rates.append(rate)
            stretch = 1.0 + rate / 20000.0  # measured/predicted grows with load
            recs = []
            for k, req in enumerate(schedule.requests):
                pred = 0.002 + 0.004 * (k % 5) / 4 * rate / 1000.0  # queueing grows with the rate
                recs.append(RequestRecord(req.request_id, req.slot, req.source, req.image, [0], {}, pred, 0.002, 0,
                                          status="completed", measured_s=pred * (stretch if k % 4 else 1.0)))
            return Session(name, repeat, recs, [], summarize(recs, "measured", {}, 0.0, 0.0, 7.0), "at_offset")

    bench = FakeBench()
    peak = find_peak(bench, conf, "greedy", validate_planners(conf)["greedy"])
    assert peak["first_failing_rate"] is not None and 0 < peak["peak_rate"] < peak["first_failing_rate"]
    for p in peak["probes"]:
        assert p["dilation"] == 7.0
        stretch = 1.0 + p["rate"] / 20000.0
        assert p["ratio_median"] == pytest.approx(stretch) and p["ratio_p95"] == pytest.approx(stretch)  # 3 in 4 stretched
        assert p["predicted_p99_s"] <= p["p99_s"] <= p["predicted_p99_s"] * stretch + 1e-12
        assert p["late_jobs"] == 0 and p["late_transfers"] == 0
    at = peak["at_peak"]
    assert at["rate"] == peak["peak_rate"] and at["sustained"] and at in peak["probes"]
    assert at["ratio_p95"] == pytest.approx(1.0 + peak["peak_rate"] / 20000.0)


def test_a_long_figure_note_is_wrapped_inside_the_figure(tmp_path):
    from types import SimpleNamespace

    from splitinfer.bench.figures import pyplot_module
    from splitinfer.bench.paper.common import save_figure

    fig, ax = pyplot_module().subplots(figsize=(6, 3.6))
    ax.plot([0, 1], [0, 1])
    note = "AlexNet, 5 UAVs, 20000 steps per run, 64 fresh slots; " * 3
    save_figure(fig, SimpleNamespace(out=tmp_path), "note.png", note)
    text = fig.texts[-1]
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    box = text.get_window_extent(renderer=FigureCanvasAgg(fig).get_renderer())
    assert box.x1 <= fig.bbox.x1 and box.y0 >= fig.bbox.y0  # nothing cut off at the edges
    assert text.get_text().count("\n") >= 1 and ax.get_position().y0 > box.y1 / fig.bbox.height
    assert (tmp_path / "note.png").stat().st_size > 0
