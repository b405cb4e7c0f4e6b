"""``nearest``: each layer of a request on the UAV nearest its camera that still has room for it.

The UAVs stay where they are, so the hot cells stay covered and no move breaks the mobility
limit. Requests are placed in arrival order (the order the swarm's queues serve them); each layer
goes to the UAV closest to the request's camera UAV (ties by id) whose memory and per-slot
compute still take it, else to the nearest one (and the plan shows the violation).

    splitinfer launch --net lenet --uavs 3 --planner examples/planners/nearest.py:NearestPlanner
"""
from splitinfer.core.caps import added_weight_bytes, within_cap
from splitinfer.core.plan import SlotPlan, SwarmState, in_fifo_order

from planner.planners.base import Planner


class NearestPlanner(Planner):
    name = "nearest"

    def decide(self, state: SwarmState) -> SlotPlan:
        positions = state.positions()  # nobody moves
        m = state.profile.weight_bytes_by_layer()
        held = {u: set() for u in state.uav_ids}  # layers each UAV holds so far
        memory = {u: 0 for u in state.uav_ids}  # their weight bytes
        mults = {u: 0.0 for u in state.uav_ids}  # multiplications taken on this slot
        routes = {}
        for req in in_fifo_order(state.requests):
            near = sorted(state.uav_ids, key=lambda u: (state.grid.distance_m(positions[req.source], positions[u]), u))
            route = []
            for j, layer in enumerate(state.profile.layers, start=1):
                def extra(u):
                    return added_weight_bytes(m[j], j, held[u], state.scenario.memory_mode)

                fits = [u for u in near if memory[u] + extra(u) <= state.kind(u).memory_bytes
                        and within_cap(mults[u] + layer.mults, state.compute_cap(u))]
                u = (fits or near)[0]
                memory[u] += extra(u)
                mults[u] += layer.mults
                held[u].add(j)
                route.append(u)
            routes[req.request_id] = tuple(route)
        return SlotPlan(positions, routes)
