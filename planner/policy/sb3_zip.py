"""A ``model.zip`` saved by stable-baselines3 (``model.save``), served as a numpy policy.

A MaskablePPO (sb3-contrib) or PPO model trained on ``splitinfer/Layer-v0`` with SB3's own API
is read without its algorithm: the zip's policy (its class, spaces and weights), checked against
the spaces the per-layer env has for the scenario served, then its actor turned into the
:class:`~planner.policy.networks.NumpyPolicy` every learned planner serves
(:func:`planner.training.sb3_weights.from_sb3`). The observation picks the view it was trained
on (``view="plain"``, ``"future"`` or ``"sim"`` in ``gymnasium.make``).

The per-layer env's spaces depend on the grid only: its roster slots are padded to
:data:`~planner.policy.session.MAX_UAVS`, so one trained on 3 UAVs serves 5 on the same grid.
A model of another grid, of ``splitinfer/Paper-v0`` or of another env is refused in one line.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

from splitinfer.core.config import Scenario
from splitinfer.core.errors import UserError

from planner.policy.networks import NumpyPolicy
from planner.policy.session import n_actions, obs_size
from planner.policy.views import VIEWS

#: what a zip must be, said in its errors
SERVED = "a MaskablePPO or PPO MlpPolicy trained on splitinfer/Layer-v0"


def is_zip(path: str | Path) -> bool:
    return Path(path).suffix == ".zip"


def read_zip(path: Path):
    """The SB3 policy in ``path`` with its weights, and the zip's data (spaces, timesteps)."""
    import zipfile

    from stable_baselines3.common.save_util import load_from_zip_file

    if not path.is_file():
        raise UserError(f"policy file not found: {path}")
    try:
        data, params, _ = load_from_zip_file(path, device="cpu")
    except (ValueError, KeyError, OSError, zipfile.BadZipFile, RuntimeError) as exc:
        raise UserError(f"{path} is not a stable-baselines3 model.zip ({type(exc).__name__})") from None
    cls = (data or {}).get("policy_class")
    if not isinstance(cls, type) or "policy" not in params:
        raise UserError(f"{path}: its policy class cannot be read (is sb3-contrib installed, for MaskablePPO?)")
    return data, params, cls


def expected_spaces(scenario: Scenario) -> tuple[dict[int, str], int]:
    """Per observation size, the view of the per-layer env giving it; and its number of actions."""
    n_cells = scenario.grid.rows * scenario.grid.cols
    return {obs_size(n_cells) + v.extra: name for name, v in VIEWS.items()}, n_actions(n_cells)


def check_spaces(path: Path, data: dict, scenario: Scenario) -> str:
    """The view the zip's observation space is, or a one-line UserError saying how its spaces differ."""
    from gymnasium import spaces

    obs, act = data.get("observation_space"), data.get("action_space")
    views, n_act = expected_spaces(scenario)
    g = scenario.grid
    here = f"splitinfer/Layer-v0 on this scenario ({g.rows}x{g.cols} grid) has Box({min(views)},) observations"
    if not isinstance(act, spaces.Discrete):
        raise UserError(f"{path.name} was trained on other spaces: actions {act}, observations {obs}; "
                        f"{here} and Discrete({n_act}) actions (served: {SERVED})")
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1 or obs.shape[0] not in views or int(act.n) != n_act:
        raise UserError(f"{path.name} was trained on other spaces: observations {obs}, actions {act}; "
                        f"{here} and Discrete({n_act}) actions")
    return views[obs.shape[0]]


def load_zip(path: str | Path, scenario: Scenario, sig: dict) -> NumpyPolicy:
    """The actor of the SB3 model in ``path`` as a numpy policy for ``scenario`` (whose policy
    signature is ``sig``), its spaces checked."""
    import torch

    from planner.training.sb3_weights import from_sb3

    path = Path(path)
    data, params, cls = read_zip(path)
    view = check_spaces(path, data, scenario)
    kwargs = dict(data.get("policy_kwargs") or {})
    try:
        policy = cls(data["observation_space"], data["action_space"], lambda _: 0.0, **kwargs)
        policy.load_state_dict(params["policy"])
    except (TypeError, RuntimeError, KeyError) as exc:
        raise UserError(f"{path.name}: its policy does not load ({type(exc).__name__}); served: {SERVED}") from None
    extractor = type(getattr(policy, "features_extractor", None)).__name__
    if extractor != "FlattenExtractor" or not hasattr(policy, "mlp_extractor"):
        raise UserError(f"{path.name}: served policies are SB3's MlpPolicy; this one has {cls.__name__} "
                        f"with {extractor}")
    if getattr(policy, "activation_fn", None) is not torch.nn.Tanh:
        act = getattr(policy.activation_fn, "__name__", policy.activation_fn)
        raise UserError(f"{path.name}: served policies use tanh (SB3's default); this one uses {act}")
    meta = {"algo": "ppo", "view": view, "trainer": "sb3", "sb3_algo": algo_name(cls),
            "steps": int(data.get("num_timesteps") or 0)}
    return from_sb3(SimpleNamespace(policy=policy), sig, meta)  # from_sb3 reads model.policy


def algo_name(policy_class: type) -> str:
    return "MaskablePPO" if "Maskable" in policy_class.__name__ else "PPO"


def zip_history(path: str | Path) -> dict:
    """What the model in ``path`` says of its training: its SB3 algorithm and ``num_timesteps``
    (``{"algo": "MaskablePPO", "steps": 256, "ppo_steps": 256}``); the rest it does not record."""
    data, _, cls = read_zip(Path(path))
    steps = int(data.get("num_timesteps") or 0)
    return {"algo": algo_name(cls), "steps": steps, "ppo_steps": steps}
