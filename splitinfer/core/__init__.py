"""The core every layer imports: nets, the cost model, channel, latency prediction, plans,
scenarios, the wire format and its seals.

It imports no Zenoh, no stable-baselines3 and nothing from the runtime, the CLI, ``devices`` or
``planner``: ``devices`` and ``planner`` build on it, and the composition above them
(``splitinfer.runtime``, ``splitinfer.cli``, ``splitinfer.bench``) builds on all three.
"""
