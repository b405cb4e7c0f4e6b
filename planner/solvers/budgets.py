"""The search budgets, in counts (never seconds), so a seeded plan is the same on any machine.

One home for the numbers every planner that searches gets, importable without numpy or torch
(the CLI's ``--help`` reads them).
"""

#: Evaluated moves per queue-aware local search (:func:`planner.solvers.local_search.improve`): enough to
#: converge on the default LeNet and AlexNet slots (0.2-2.7k moves measured) and most of the
#: way on VGG16 (5-11k).
SEARCH_MOVES = 4000

#: Branch-and-bound nodes per MILP solve (:func:`planner.solvers.milp.solve_placement`); most default
#: slots need 1, a VGG16 slot of 6 requests proved optimal in 2.6k nodes (25 s).
MILP_NODES = 500

#: Schedules listed per chunk of one capture UAV's requests by the queue bound
#: (:func:`planner.solvers.queue_bound.queue_bound`): three simultaneous LeNet requests (7,776).
QUEUE_SCHEDULES = 10_000
