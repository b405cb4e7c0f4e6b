"""stable-baselines3 models that log nowhere.

Without a logger of its own, every ``learn()`` of an SB3 model configures its default one, which
makes an empty ``SB3-<date>`` folder in the system's temporary directory and leaves it there: one
a training run, a rollout chunk or a test. Our runs keep their own records (curves, meta), so
each model gets a logger with no outputs and no folder.
"""
from __future__ import annotations

from stable_baselines3.common.logger import Logger


def log_nowhere(model):
    """``model`` with a logger that writes nothing anywhere (no temporary folder); returns it."""
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model
