"""A trained policy making a slot's decisions: the per-slot decision session, the views policies
observe it through (fixed-size and any-swarm), the numpy networks, their files, and serving."""
