"""The planners, one module per named planner, their base class and the registry of their names."""
