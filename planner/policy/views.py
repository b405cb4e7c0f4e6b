"""How a policy with a fixed-size input sees a :class:`~planner.policy.session.SlotSession`: three
views, each giving ``new_session``, ``mask`` and ``observe`` (:mod:`planner.policy.any_swarm` gives
the same three for a swarm of any size). :data:`VIEWS` names them as policy files and
:class:`planner.training.layer_env.LayerEnv` do.

**plain** (:class:`PlainView`): the session's own observation (:meth:`SlotSession.observation`,
at most :data:`~planner.policy.session.MAX_UAVS` UAVs).

**future** (:class:`FutureView`): the plain observation followed by :func:`future_features`, the
slot's coming requests.

**sim** (:class:`SimView`): :class:`FutureView`'s observation, plus what each candidate UAV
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
from splitinfer.core.plan import SwarmState

from planner.policy.session import MAX_UAVS, SlotSession


class PlainView:
    """The session's own fixed-size observation and mask (``obs_size`` values)."""

    name = "plain"
    extra = 0  # values appended to obs_size

    @staticmethod
    def new_session(state: SwarmState, masked: bool = True, rewarded: bool = True) -> SlotSession:
        return SlotSession(state, masked=masked, rewarded=rewarded)

    @staticmethod
    def mask(session: SlotSession) -> np.ndarray:
        return session.mask()

    @staticmethod
    def observe(session: SlotSession, mask: np.ndarray) -> np.ndarray:
        return session.observation(mask)


#: what :class:`FutureView` appends: 4 globals, then one value per UAV slot
N_FUTURE = 4 + MAX_UAVS


def future_features(session: SlotSession, size: int = N_FUTURE) -> np.ndarray:
    """The requests still to come, seen from the layer being placed (zeros while positioning).

    Why: the expert splits a request's layers over two UAVs when the next requests would
    otherwise queue behind it (VGG16 slots of 5-8 requests); whether they will is not in
    :meth:`SlotSession.observation`, which shows only the request at hand. Times are in units of
    ``scale`` from the moment the current layer's input is ready: the next request's arrival
    (clipped to -10..10; 10 when none), later requests already waiting / 5, later requests
    arriving within 2 x scale / 5, requests left after this one / 10; per UAV slot, later requests
    from that UAV arriving within 2 x scale / 3. ``size``: 4 + the most UAV slots (the any-swarm
    view has 20).
    """
    out = np.zeros(size, dtype=np.float32)
    if session.done or session.positioning:
        return out
    _, _, _, ready = session.holder_ready()
    later = session.reqs[session.look.pos // session.L + 1:]
    if later:
        gap = (np.array([r.offset_s for r in later]) - ready) / session.scale
        out[0] = np.clip(gap[0], -10.0, 10.0)
        out[1] = (gap <= 0).sum() / 5.0
        out[2] = ((gap > 0) & (gap <= 2.0)).sum() / 5.0
        for r, g in zip(later, gap):
            if g <= 2.0:
                out[4 + session.slot_of[r.source]] += 1.0 / 3.0
    else:
        out[0] = 10.0
    out[3] = len(later) / 10.0
    return out


class FutureView(PlainView):
    """:class:`PlainView`'s observation followed by :func:`future_features` (``obs_size + N_FUTURE`` values)."""

    name = "future"
    extra = N_FUTURE

    @staticmethod
    def observe(session: SlotSession, mask: np.ndarray) -> np.ndarray:
        return np.concatenate([session.observation(mask), future_features(session)])


#: values appended after :data:`N_FUTURE`
N_SIM = 3 * MAX_UAVS


def sim_features(session: SlotSession, mask: np.ndarray, max_uavs: int = MAX_UAVS) -> np.ndarray:
    """The three rows of **sim** in the module docstring, ``max_uavs`` UAV slots each (the any-swarm view has 20)."""
    out = np.zeros((3, max_uavs), dtype=np.float32)
    if session.done or session.positioning:
        return out.ravel()
    req, j = session.current()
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
    tail = session.tail_mults[j]  # mults of layers j+1..L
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

    name = "sim"
    extra = N_FUTURE + N_SIM

    @staticmethod
    def observe(session: SlotSession, mask: np.ndarray) -> np.ndarray:
        return np.concatenate([session.observation(mask), future_features(session), sim_features(session, mask)])


#: view name (a policy file's ``"view"``, :class:`~planner.training.layer_env.LayerEnv`'s ``view``) -> view
VIEWS = {v.name: v for v in (PlainView, FutureView, SimView)}
