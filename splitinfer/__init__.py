"""splitinfer: split inference of real CNNs across emulated UAV workers over Zenoh.

Importing this package stays light: the core modules (nets, costs, channel, latency, config)
pull in torch only where they need it, never the runtime, Zenoh or stable-baselines3.
"""

__version__ = "0.1.0"
