"""A trained model directory (``coopmanip train``) as a policy over the PettingZoo dicts."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from baselines.rl.features import ObservationFeatures
from baselines.rl.train import CONFIG_FILE, MODEL_FILE, VECNORM_FILE, algo_class, scenario_overrides

__all__ = ["RLPolicy", "INTERFACE_FIELDS"]

#: the scenario fields that belong to the policy (its interface), not to the evaluated scenario
INTERFACE_FIELDS = ("action_mode", "action_scale", "dt", "physics_substeps")


class RLPolicy:
    """``policy(observations) -> actions`` (normalized, deterministic) for a model directory.

    ``RLPolicy(path, name=None)``; ``interface`` holds the scenario overrides the policy needs
    (:data:`INTERFACE_FIELDS`: control period, sub-steps, action mode and scale), ``period`` is
    its control period [s], ``adapter`` the layout it was trained in (``centralized`` or
    ``shared``). Its observation is built by the same :meth:`ObservationFeatures.learner` as the
    training VecEnv's, then normalized by the saved ``VecNormalize`` statistics.
    """

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        path = Path(path)
        if not (path / MODEL_FILE).exists():
            raise FileNotFoundError(f"{path} is not a model directory of `coopmanip train` (no {MODEL_FILE})")
        self.path = path
        self.config = json.loads((path / CONFIG_FILE).read_text())
        self.name = name or f"rl:{path.name}"
        self.model = algo_class(self.config["algo"]).load(str(path / MODEL_FILE), device="cpu")
        with open(path / VECNORM_FILE, "rb") as fh:
            self.vecnormalize = pickle.load(fh)
        self.vecnormalize.training = False
        over = scenario_overrides(self.config["env"])
        self.interface: dict[str, Any] = {k: over[k] for k in INTERFACE_FIELDS if k in over}
        self.period = float(self.interface["dt"])
        self.adapter = self.config["env"]["adapter"]
        self._fields = tuple(self.config["env"]["fields"])
        self._features: ObservationFeatures | None = None
        self._agents: list[str] = []

    def reset(self, env: Any) -> None:
        """Bind to an environment's agents (its public face: ``possible_agents``)."""
        self._agents = list(env.possible_agents)
        self._features = ObservationFeatures(self._fields, len(self._agents))

    def __call__(self, observations: dict) -> dict:
        """The deterministic normalized actions ``{agent: (6,)}`` for the step's observations."""
        if self._features is None:
            raise RuntimeError("RLPolicy.reset(env) must be called before the policy acts")
        obs = np.stack([observations[a] for a in self._agents])[None]
        x = self.vecnormalize.normalize_obs(self._features.learner(self.adapter, obs))
        act, _ = self.model.predict(x, deterministic=True)
        act = np.asarray(act, dtype=np.float64).reshape(len(self._agents), 6)
        return {a: act[i] for i, a in enumerate(self._agents)}
