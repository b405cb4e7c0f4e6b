"""The best checkpoint of a PPO run: the served policy scored on held-out slots every ``every``
steps and at the end; the lowest score's weights are kept (a run whose greedy policy swings
between plans from one rollout to the next keeps its best, chosen on slots it never trains on)."""
from __future__ import annotations

import copy


def best_callback(every: int, score_of, best: dict):
    """An SB3 callback keeping in ``best`` the ``score``, ``steps`` and policy ``state`` (a
    ``state_dict`` copy) of the lowest ``score_of(model)`` seen every ``every`` steps and at the end."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Best(BaseCallback):
        def _on_training_start(self) -> None:
            self.next, self.last = self.num_timesteps + every, None

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next = self.num_timesteps + every
                self._score()
            return True

        def _on_training_end(self) -> None:
            if self.last != self.num_timesteps:
                self._score()

        def _score(self) -> None:
            self.last = self.num_timesteps
            score = score_of(self.model)
            if "score" not in best or score < best["score"]:
                best.update(score=score, steps=self.num_timesteps, state=copy.deepcopy(self.model.policy.state_dict()))

    return Best()
