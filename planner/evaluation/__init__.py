"""Planners scored on the cost model: the slots they plan (seeded runs and random slots), the
constraint respect of a plan, and the comparison ``splitinfer plan`` prints."""
