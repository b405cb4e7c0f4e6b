"""The ``sim`` observation: :class:`~planner.session.FutureView`'s, plus what each candidate UAV
really costs under the cost model's queues.

Why: the per-UAV times of :meth:`SlotSession.uav_features` come from
:class:`splitinfer.core.latency.QueueTracker`, a list-scheduling estimate that serves each UAV's
radio and compute in the order layers are *placed*. When a request's last layers go to another
UAV, the transfer is booked on the holder's radio at the end of that request, and every later
request from the same source then reads as waiting behind it on every UAV, so moving it off the
busy source looks useless. :func:`splitinfer.core.latency.simulate` (what
:func:`splitinfer.core.plan.evaluate` scores) serves each resource in order of readiness, so the
radio is free in between and moving the request is worth a whole request's compute (the VGG16
policy's worst held-out slots, 20-25 % over greedy+search, are exactly this).

Appended per UAV slot, for the layer being placed, from ``simulate`` over every request placed
so far (earlier ones whole, the current one up to here) with the layer on that UAV, in units of
``scale``, zero where the mask forbids it: when the layer would finish (from the moment its
input is ready), that plus the rest of the request's compute on that UAV, and how much the
placement delays the requests already placed (clipped at 10). Zeros while positioning.
"""
from __future__ import annotations

import numpy as np

from splitinfer.core.latency import Timed, compute_s, simulate

from planner.session import MAX_UAVS, N_FUTURE, FutureView, SlotSession, future_features

#: values appended after :data:`planner.session.N_FUTURE`
N_SIM = 3 * MAX_UAVS


def sim_features(session: SlotSession, mask: np.ndarray, max_uavs: int = MAX_UAVS) -> np.ndarray:
    """The three rows of the module docstring, ``max_uavs`` UAV slots each (the any-swarm view has 20)."""
    out = np.zeros((3, max_uavs), dtype=np.float32)
    if session.done or session.positioning:
        return out.ravel()
    req, j = session._current()
    k = session.look.pos // session.L
    placed = [Timed(r.request_id, r.source, r.offset_s, tuple(session.routes[r.request_id]))
              for r in session.reqs[:k]]
    prefix = tuple(session.routes[req.request_id])
    e, rates, scale = session.e, session.rates, session.scale
    profile = session.profile

    def run(route):
        return simulate(profile, placed + ([Timed(req.request_id, req.source, req.offset_s, route)] if route else []),
                        e, rates)

    base = run(prefix)
    ready = base[req.request_id] if prefix else req.offset_s
    before = sum(base[t.request_id] for t in placed)
    tail = session._tail[j]  # mults of layers j+1..L
    for slot, u in enumerate(session.ids):
        if not mask[slot]:
            continue
        done = run(prefix + (u,))
        finish = done[req.request_id] - ready
        out[0, slot] = min(finish / scale, 10.0)
        out[1, slot] = min((finish + compute_s(tail, e[u])) / scale, 10.0)
        out[2, slot] = min(max(0.0, sum(done[t.request_id] for t in placed) - before) / scale, 10.0)
    return out.ravel()


class SimView(FutureView):
    """:class:`FutureView`'s observation followed by :func:`sim_features` (``obs_size + N_FUTURE + N_SIM``)."""

    @staticmethod
    def observe(session: SlotSession, mask: np.ndarray) -> np.ndarray:
        return np.concatenate([session.observation(mask), future_features(session), sim_features(session, mask)])


N_EXTRA = N_FUTURE + N_SIM
