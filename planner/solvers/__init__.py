"""What the planners solve with: resource ledgers, legal formations, the queued scorer, greedy
list scheduling, the queue-aware local search, the flow MILP, exhaustive enumeration, placement at
fixed positions, the formation hill climb, and the budgets every search gets."""
