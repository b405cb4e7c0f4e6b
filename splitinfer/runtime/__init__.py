"""The runtime: a coordinator that composes the planner with the emulated UAV workers (devices/).

Import :mod:`splitinfer.runtime.coordinator` for :func:`run_launch`; this package itself stays
empty so importing the core never pulls in Zenoh.
"""
