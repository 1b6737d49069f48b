"""IPPO and MAPPO on stable-baselines3 over the RL-ready environment (:mod:`coopmanip_env.rl_mode`).

::

    coopmanip train --algo mappo --scenario paper-1 --timesteps 200000 --seed 0 --out runs/mappo0
    coopmanip train --algo ippo  ...                        # --timesteps counts TEAM steps here

**Policies** (``SplitActorCriticPolicy`` of :func:`split_policy_class`, one SB3 ``ActorCriticPolicy``): one actor shared
by every agent (parameter sharing), acting on the agent's own RL-mode observation only (no
agent id: the grasp point says which agent it is, so the actor runs with any team size); the
critic sees

- ``ippo``: the same own observation (an independent critic per agent, shared weights);
- ``mappo``: the *joint* observation, every agent's RL-mode observation in ring order starting
  at its own (a centralized critic, used only in training).

Each learner slot's row is ``[own (d) | joint (N d)]`` (:class:`TeamObservation`); the policy
splits it (IPPO never reads the joint part). Why SB3 and not a MARL library: the project's
learners, normalisation, checkpoints and evaluation are SB3's already, and IPPO/MAPPO with
parameter sharing are PPO with a split network; RLlib is the distributed route (``--engine rllib``).

**Environment and accounting.** ``n_envs`` copies of :class:`TeamObservation` over
:class:`RandomizedRLEnv` (fault, saturation and mass randomization by default, the paper's fault
schedule held out: training never sees a fault at 85 s on agents 1 and 3 with those
efficiencies except by chance of the uniform draws), vectorized by SuperSuit and seeded through
``venv.venv.reset(seed=...)`` (copy j: seed + j). SB3 counts agent-steps; the command line's
``--timesteps`` is team-steps, learned as ``team_steps * N`` agent-steps; ``config.json``
records both. :class:`TeamMonitor` writes ``monitor.csv`` with one row per *team* episode
(the team return, the sum of the mode's ``team_reward``; its length in team-steps) and gives
SB3 one ``episode`` info per team episode, so ``rollout/ep_rew_mean`` is the team return.

**Checkpoints and resuming** (as :mod:`baselines.rl.train`): ``config.json`` is written when a run
starts (``training.finished: False``) and updated at every checkpoint; a checkpoint
``OUT/checkpoints/model_<team-step>_steps.zip`` (the PPO model with its optimizer state) is saved
every ``checkpoint_freq`` team-steps. ``train_marl(cfg, out, resume=True)`` (``coopmanip train
--algo mappo ... --out OUT --resume``) continues from the newest one with the saved config;
``monitor.csv`` is appended row by row while training, a resumed session writes
``resumed_<team-step>.monitor.csv`` (:func:`baselines.rl.train.read_monitor` reads them as one list).
"""

from __future__ import annotations

import copy
import csv
import functools
import json
import time
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import VecEnvWrapper

from baselines.hyperparams import MARL_ALGOS, MARL_DEFAULTS
from baselines.rl.randomization import DomainRandomization, plant_seed
from baselines.rl.train import (
    CHECKPOINT_FREQ,
    CKPT_DIR,
    CKPT_PREFIX,
    CONFIG_FILE,
    latest_checkpoint,
    monitor_name,
    resume_point,
    save_config,
)
from baselines.study.outputs import OutputFolder, atomic_target
from coopmanip_env.env import CoopManipEnv
from coopmanip_env.rl_mode import EnvWrapperFaces, RLMode, RLReadyEnv
from coopmanip_env.scenario import ScenarioConfig, make_scenario

__all__ = ["MARL_ALGOS", "CRITICS", "MARL_DEFAULTS", "RandomizedRLEnv", "TeamObservation", "TeamMonitor",
           "split_policy_class", "marl_config", "warm_start", "POLICY_KEYS", "train_marl", "TeamCheckpoint", "MARLPolicy"]

#: algorithm -> what its critic sees
CRITICS = {"ippo": "own", "mappo": "joint"}
assert tuple(CRITICS) == MARL_ALGOS


class RandomizedRLEnv(RLReadyEnv):
    """:class:`RLReadyEnv` whose scenario is redrawn at every reset from ``randomization``
    (:class:`DomainRandomization`; None: never). ``reset(seed)`` seeds the draws' generator, the
    plant is then reset with a seed drawn from it (as :class:`baselines.rl.randomization.RandomizedParallelEnv`)."""

    def __init__(self, base: ScenarioConfig, mode: RLMode | None = None, randomization: DomainRandomization | None = None,
                 render_mode: str | None = None) -> None:
        super().__init__(base, mode, render_mode=render_mode)
        self.base = self.config
        self.randomization = randomization if randomization is not None and randomization.active else None
        self._draws, _ = seeding.np_random(None)

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Draw a scenario (seeded by ``seed`` if given), then reset the plant with a drawn seed."""
        if self.randomization is None:
            return super().reset(seed=seed, options=options)
        if seed is not None:
            self._draws, _ = seeding.np_random(seed)
        cfg, _ = self.randomization.draw(self.base, self._draws)
        self.env.close()
        self.env = CoopManipEnv(cfg, render_mode=self.render_mode)
        return super().reset(seed=plant_seed(self._draws), options=options)


class TeamObservation(EnvWrapperFaces, ParallelEnv):
    """Each agent's row ``[own (d) | joint (N d)]``: its RL-mode observation, then every agent's in
    ring order from its own (the centralized critic's input). Rewards, ends and infos pass through."""

    metadata: dict[str, Any] = RLReadyEnv.metadata

    def __init__(self, env: RLReadyEnv) -> None:
        self.env = env
        self.possible_agents = list(env.possible_agents)
        self.render_mode = env.render_mode
        n = len(self.possible_agents)
        self.own_dim = int(env.observation_space(self.possible_agents[0]).shape[0])
        box = gymnasium.spaces.Box(-1.0, 1.0, ((n + 1) * self.own_dim,), np.float32)
        self.observation_spaces = {a: box for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}

    @property
    def agents(self) -> list[str]:
        """The live agents."""
        return self.env.agents

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """Box ((N + 1) d,) float32."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The RL-mode action space."""
        return self.action_spaces[agent]

    def _rows(self, obs: dict) -> dict:
        names = self.possible_agents
        n = len(names)
        own = [obs[a] for a in names]
        return {a: np.concatenate([own[i]] + [own[(i + j) % n] for j in range(n)]) for i, a in enumerate(names)}

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """The wrapped env's reset, rows extended."""
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._rows(obs), infos

    def step(self, actions: dict) -> tuple[dict, dict, dict, dict, dict]:
        """The wrapped env's step, rows extended."""
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        return self._rows(obs), rewards, terms, truncs, infos



class TeamMonitor(VecEnvWrapper):
    """One monitor row per team episode over a VecEnv whose slots are ``n_agents`` consecutive
    agents of each team (SuperSuit's layout): the team return (sum of ``info["team_reward"]``,
    the same in every slot) and the length in team-steps; the ``episode`` info SB3 logs is put in
    the team's first slot only. ``filename``: the CSV (columns ``r, l, t``; None: none written)."""

    def __init__(self, venv: Any, n_agents: int, filename: str | Path | None = None) -> None:
        super().__init__(venv)
        self.n_agents = int(n_agents)
        self.n_teams = venv.num_envs // self.n_agents
        self._ret = np.zeros(self.n_teams)
        self._len = np.zeros(self.n_teams, dtype=int)
        self._t0 = time.time()
        self.episodes: list[tuple[float, int]] = []
        self._file = None
        if filename is not None:
            self._file = open(filename, "w", newline="")  # closed in close()
            # a "#" comment line, as SB3's Monitor, so that CSV readers skip it
            self._file.write("#" + json.dumps({"t_start": self._t0, "unit": "team episodes, length in team-steps"}) + "\n")
            self._writer = csv.writer(self._file)
            self._writer.writerow(["r", "l", "t"])

    def reset(self) -> Any:
        """Reset the teams' sums and the wrapped VecEnv."""
        self._ret[:] = 0
        self._len[:] = 0
        return self.venv.reset()

    def step_wait(self) -> Any:
        """The wrapped step; a team's episode is recorded once, at its first slot."""
        obs, rewards, dones, infos = self.venv.step_wait()
        N = self.n_agents
        for b in range(self.n_teams):
            k = b * N
            self._ret[b] += float(infos[k].get("team_reward", rewards[k]))
            self._len[b] += 1
            if dones[k]:
                r, n = float(self._ret[b]), int(self._len[b])
                infos[k] = {**infos[k], "episode": {"r": r, "l": n, "t": round(time.time() - self._t0, 6)}}
                self.episodes.append((r, n))
                if self._file is not None:
                    self._writer.writerow([r, n, round(time.time() - self._t0, 6)])
                    self._file.flush()
                self._ret[b] = 0.0
                self._len[b] = 0
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Close the CSV and the wrapped VecEnv."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self.venv.close()


class TeamCheckpoint(CheckpointCallback):
    """SB3's ``CheckpointCallback`` counting team-steps (SB3 counts agent-steps, ``n_agents`` per
    team-step): ``out/checkpoints/model_<team-step>_steps.zip`` (the PPO model with its optimizer
    state, written atomically) at the first step at or past every multiple of ``freq`` team-steps,
    counted from the run's start (so a resumed session keeps the grid); then ``on_save(team_step)``."""

    def __init__(self, out: Path, n_agents: int, freq: int, on_save: Any) -> None:
        super().__init__(save_freq=int(freq), save_path=str(Path(out) / CKPT_DIR), name_prefix=CKPT_PREFIX)
        self.n_agents, self.on_save = int(n_agents), on_save
        self._last = 0

    def _team_step(self) -> int:
        return int(self.model.num_timesteps) // self.n_agents

    def _checkpoint_path(self, checkpoint_type: str = "", extension: str = "") -> str:
        return str(Path(self.save_path) / f"{self.name_prefix}_{checkpoint_type}{self._team_step()}_steps.{extension}")

    def _init_callback(self) -> None:
        super()._init_callback()
        self._last = self._team_step() // self.save_freq

    def _on_step(self) -> bool:
        k = self._team_step() // self.save_freq
        if k > self._last:
            self._last = k
            with atomic_target(self._checkpoint_path(extension="zip")) as tmp:  # an interrupt leaves no half zip
                self.model.save(tmp)
            self.on_save(self._team_step())
        return True


@functools.cache
def split_policy_class() -> type:
    """``SplitActorCriticPolicy``, built once on first use (torch is imported then)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    class _SplitExtractor(torch.nn.Module):
        """Actor MLP on features[:, :own_dim]; critic MLP on the same (``own``) or on features[:, own_dim:] (``joint``)."""

        def __init__(self, own_dim: int, features_dim: int, net_arch: list[int], activation: type, critic: str) -> None:
            super().__init__()
            self.own_dim, self.critic = own_dim, critic

            def mlp(n_in: int) -> torch.nn.Sequential:
                layers: list[torch.nn.Module] = []
                for width in net_arch:
                    layers += [torch.nn.Linear(n_in, width), activation()]
                    n_in = width
                return torch.nn.Sequential(*layers)

            self.policy_net = mlp(own_dim)
            self.value_net = mlp(own_dim if critic == "own" else features_dim - own_dim)
            self.latent_dim_pi = self.latent_dim_vf = net_arch[-1]

        def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return self.forward_actor(features), self.forward_critic(features)

        def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
            return self.policy_net(features[:, : self.own_dim])

        def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
            x = features[:, : self.own_dim] if self.critic == "own" else features[:, self.own_dim :]
            return self.value_net(x)

    class SplitActorCriticPolicy(ActorCriticPolicy):
        """PPO's actor-critic with the actor on the own observation and the critic on the own
        (``critic="own"``, IPPO) or the joint observation (``"joint"``, MAPPO)."""

        def __init__(self, *args: Any, own_dim: int, critic: str = "own", **kwargs: Any) -> None:
            if critic not in ("own", "joint"):
                raise ValueError(f"critic must be 'own' or 'joint', got {critic!r}")
            self.own_dim, self.critic = int(own_dim), critic
            super().__init__(*args, **kwargs)

        def _build_mlp_extractor(self) -> None:
            arch = self.net_arch if isinstance(self.net_arch, list) and self.net_arch else [64, 64]
            self.mlp_extractor = _SplitExtractor(  # type: ignore[assignment]
                self.own_dim, self.features_dim, list(arch), self.activation_fn, self.critic)

    return SplitActorCriticPolicy


#: run-config keys of the policy itself that ``ppo=`` may carry too (``--set net_arch=[128,128]``)
POLICY_KEYS = ("net_arch", "log_std_init")


def marl_config(algo: str, scenario: str, team_steps: int, seed: int, *, overrides: dict | None = None,
                mode: dict | None = None, randomization: dict | str | None = "default", n_envs: int | None = None,
                ppo: dict | None = None, init_from: str | Path | None = None,
                checkpoint_freq: int = CHECKPOINT_FREQ) -> dict:
    """The run config of an IPPO or MAPPO run (:data:`MARL_DEFAULTS` with the given changes).

    ``ppo``: PPO constructor arguments, or the policy's :data:`POLICY_KEYS`. ``init_from``: a
    finished IPPO/MAPPO output directory whose weights start this run (:func:`warm_start`; its
    algorithm, observation layout and network must match this run's; the action noise is the source's
    unless ``log_std_init`` is given). ``checkpoint_freq``: team-steps between checkpoints."""
    if algo not in CRITICS:
        raise ValueError(f"algo must be one of {MARL_ALGOS}, got {algo!r}")
    if isinstance(checkpoint_freq, bool) or not isinstance(checkpoint_freq, int) or checkpoint_freq < 1:
        raise ValueError(f"checkpoint_freq must be a positive number of team-steps, got {checkpoint_freq!r}")
    cfg = copy.deepcopy(MARL_DEFAULTS)
    ppo = dict(ppo or {})
    policy = {k: ppo.pop(k) for k in POLICY_KEYS if k in ppo}
    unknown = sorted(set(mode or {}) - set(cfg["mode"]))
    if unknown:
        raise ValueError(f"unknown RLMode field(s) {unknown}; the fields are {sorted(cfg['mode'])}")
    cfg["overrides"].update(overrides or {})
    cfg["mode"].update(mode or {})
    if randomization != "default":
        cfg["randomization"] = randomization
    if n_envs is not None:
        cfg["n_envs"] = int(n_envs)
    cfg["ppo"].update(ppo)
    if "net_arch" in policy:
        arch = policy["net_arch"]
        widths_ok = isinstance(arch, list) and all(isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in arch)
        if not widths_ok or not arch:
            raise ValueError(f"net_arch must be a non-empty list of positive layer widths, got {arch!r}")
        cfg["net_arch"] = arch
    if "log_std_init" in policy:
        v = policy["log_std_init"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not -20.0 <= v <= 2.0:
            raise ValueError(f"log_std_init must be a number in [-20, 2] (log of the action noise's std), got {v!r}")
        cfg["log_std_init"] = float(v)
    RLMode(**cfg["mode"])  # validated now
    DomainRandomization.from_dict(cfg["randomization"])
    cfg.update(algo=algo, critic=CRITICS[algo], scenario=scenario, team_steps=int(team_steps), seed=int(seed),
               checkpoint_freq=checkpoint_freq)
    if init_from is not None:
        cfg["init_from"] = _source_record(Path(init_from), cfg, reset_log_std="log_std_init" in policy)
    return cfg


def _source_record(path: Path, cfg: dict, reset_log_std: bool) -> dict:
    """What ``config.json`` keeps of a warm start's source run (checked against ``cfg``)."""
    import hashlib

    config_file, model_file = path / "config.json", path / "model.zip"
    for f in (config_file, model_file):
        if not f.is_file():
            raise ValueError(f"init_from: {f} does not exist (a finished --algo ippo|mappo output directory holds "
                             "config.json and model.zip)")
    src = json.loads(config_file.read_text())
    if src.get("algo") not in CRITICS:
        raise ValueError(f"init_from: {path} holds a {src.get('algo')!r} run, not an ippo/mappo one")
    for key in ("algo", "net_arch"):
        if src.get(key) != cfg[key]:
            raise ValueError(f"init_from: {path} has {key}={src.get(key)!r}, this run {key}={cfg[key]!r} (they must match)")
    if src["mode"]["team_view"] != cfg["mode"]["team_view"]:
        raise ValueError(f"init_from: {path} observes team_view={src['mode']['team_view']!r}, this run "
                         f"{cfg['mode']['team_view']!r}: the observation layouts differ")
    chain = list(src.get("init_from", {}).get("chain", []))
    chain.append({"path": str(path), "team_steps": int(src.get("training", {}).get("team_steps", src["team_steps"])),
                  "wall_time_s": src.get("training", {}).get("wall_time_s"),
                  "command": src.get("command")})
    return {"path": str(path), "model_sha256": hashlib.sha256(model_file.read_bytes()).hexdigest(),
            "reset_log_std": bool(reset_log_std), "chain": chain}


def warm_start(model: Any, cfg: dict) -> None:
    """Load the weights of ``cfg["init_from"]``'s model into ``model`` (same shapes: checked);
    with ``reset_log_std`` the action noise starts at this run's ``log_std_init`` instead."""
    import torch
    from stable_baselines3 import PPO

    src = PPO.load(str(Path(cfg["init_from"]["path"]) / "model.zip"), device="cpu",
                   custom_objects={"policy_class": split_policy_class()})
    if src.observation_space.shape != model.observation_space.shape:
        raise ValueError(f"init_from: the source's observation is {src.observation_space.shape}, this run's "
                         f"{model.observation_space.shape} (another team size?)")
    state = src.policy.state_dict()
    if cfg["init_from"]["reset_log_std"]:
        state["log_std"] = torch.full_like(state["log_std"], float(cfg["log_std_init"]))
    model.policy.load_state_dict(state)


def _base(cfg: dict) -> ScenarioConfig:
    over = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg["overrides"].items()}
    return make_scenario(cfg["scenario"], **{**over, "action_mode": "normalized"})


def make_team_env(cfg: dict, randomized: bool = True, **overrides: Any) -> TeamObservation:
    """One :class:`TeamObservation` over the run's (randomized) RL-ready env; ``overrides`` change the scenario."""
    base = _base(cfg)
    if overrides:
        base = make_scenario(base, **overrides)
    rand = DomainRandomization.from_dict(cfg["randomization"]) if randomized else None
    return TeamObservation(RandomizedRLEnv(base, RLMode(**cfg["mode"]), rand))


def train_marl(cfg: dict, out: str | Path | None = None, progress_bar: bool = False, threads: int = 1,
               resume: bool = False, callback: Any = None) -> tuple[Any, dict]:
    """Train the run of ``cfg`` (:func:`marl_config`); returns (SB3 PPO model, saved config).

    With ``out``: ``config.json`` at the start (``training.finished: False``, updated at every
    checkpoint), checkpoints in ``out/checkpoints`` every ``cfg["checkpoint_freq"]`` team-steps,
    ``monitor.csv`` appended while training; then ``model.zip`` and the final ``config.json`` (team-
    and agent-steps, wall time, load), written atomically and listed with the monitor files in
    ``manifest.json`` (:class:`baselines.study.outputs.OutputFolder`; ``partial`` if interrupted).
    ``resume``: continue from the newest checkpoint in ``out`` with the saved config (``cfg`` may
    then hold only ``team_steps``, which raises the total); without one, start from scratch. A
    fresh start refuses an ``out`` holding checkpoints (``ValueError``): they would mix two runs.
    ``callback``: an SB3 callback run after the checkpointing one (e.g. to watch the run)."""
    import supersuit as ss
    import torch
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(int(threads))
    ckpt = None
    if out is not None:
        out = Path(out)
        if not resume and latest_checkpoint(out) is not None:
            raise ValueError(f"{out / CKPT_DIR} holds checkpoints of an earlier run: resume it or choose another out")
        cfg, ckpt = resume_point(out, cfg, resume, "team_steps")
    elif resume:
        raise ValueError("resume needs the run's output directory (out)")
    if ckpt is None and "critic" not in cfg:
        raise ValueError(f"cfg: no checkpoint to resume from in {out}, so a whole run config (marl_config) is needed, "
                         f"got the keys {sorted(cfg)}")
    start = ckpt[1] if ckpt is not None else 0
    # a resumed session draws new episodes rather than replaying the first session's from its seed
    seed = int(cfg["seed"]) if start == 0 else int(np.random.SeedSequence([int(cfg["seed"]), start]).generate_state(1)[0])
    cfg = {**cfg, "_progress_bar": progress_bar, "_session_seed": seed}
    set_random_seed(seed)  # numpy, random, torch; SuperSuit's VecEnv cannot be seeded through SB3
    env = make_team_env(cfg)
    n = len(env.possible_agents)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), int(cfg["n_envs"]), num_cpus=0,
                                 base_class="stable_baselines3")
    venv.venv.reset(seed=seed)  # copy j: seed + j (then each stream continues)
    if out is None:
        return _learn(cfg, env, venv, n, None, None, callback)
    command = str(cfg.get("command") or "coopmanip train --algo " + cfg["algo"]).split()
    with OutputFolder(out, command=command, config={k: cfg[k] for k in ("algo", "scenario", "seed", "team_steps")}) as folder:
        model, saved = _learn(cfg, env, venv, n, out, ckpt, callback)
        with folder.target("model.zip") as tmp:
            model.save(tmp)
        folder.write_json(CONFIG_FILE, saved)
        for f in sorted(out.glob("*monitor.csv")):
            folder.record(f.name)
    return model, saved


def _learn(cfg: dict, env: TeamObservation, venv: Any, n: int, out: Path | None,
           ckpt: tuple[Path, int] | None, extra: Any = None) -> tuple[Any, dict]:
    """PPO with the split policy on ``venv`` up to the run's team-steps, from scratch (warm-started
    if ``init_from``) or from the checkpoint ``ckpt`` (path, team-step); (model, config with the
    training record). With ``out``: the monitor, checkpoints and ``config.json`` updates there."""
    import os

    from stable_baselines3 import PPO

    start = ckpt[1] if ckpt is not None else 0
    monitor = TeamMonitor(venv, n, None if out is None else out / monitor_name(start))
    prior = cfg.get("training", {}) if ckpt is not None else {}
    if ckpt is not None:  # the checkpoint's weights and optimizer state; a warm start was applied when the run began
        model = PPO.load(str(ckpt[0]), env=monitor, device="cpu", custom_objects={"policy_class": split_policy_class()})
    else:
        policy_kwargs = {"own_dim": env.own_dim, "critic": cfg["critic"], "net_arch": list(cfg["net_arch"]),
                         "log_std_init": float(cfg["log_std_init"])}
        model = PPO(split_policy_class(), monitor, policy_kwargs=policy_kwargs, verbose=0, device="cpu", **cfg["ppo"])
        if "init_from" in cfg:
            warm_start(model, cfg)
    sessions = list(prior.get("sessions", [])) + [{"from_team_step": start, "seed": cfg["_session_seed"]}]
    t0 = time.time()

    def record(finished: bool) -> dict:
        saved = {k: v for k, v in copy.deepcopy(cfg).items() if not k.startswith("_")}
        # wall time summed over sessions, each up to its last checkpoint (later work is trained again)
        t: dict[str, Any] = {
            "agent_steps": int(model.num_timesteps), "team_steps": int(model.num_timesteps) // n, "n_agents": n,
            "team_episodes": int(prior.get("team_episodes", 0)) + len(monitor.episodes),
            "wall_time_s": float(prior.get("wall_time_s", 0.0)) + time.time() - t0,
            "load_average": list(os.getloadavg()), "finished": finished, "sessions": sessions}
        saved["training"] = t
        chain = saved.get("init_from", {}).get("chain", [])
        if chain:  # this stage and every stage before it, as a warm-started run's cost is theirs too
            t["total_team_steps"] = t["team_steps"] + sum(int(c["team_steps"]) for c in chain)
            t["total_wall_time_s"] = t["wall_time_s"] + sum(float(c["wall_time_s"] or 0.0) for c in chain)
        return saved

    callbacks = [] if extra is None else [extra]
    if out is not None:
        save_config(record(False), out / CONFIG_FILE)
        callbacks.insert(0, TeamCheckpoint(out, n, int(cfg.get("checkpoint_freq", CHECKPOINT_FREQ)),
                                           lambda _: save_config(record(False), out / CONFIG_FILE)))
    remaining = int(cfg["team_steps"]) * n - int(model.num_timesteps)
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks), progress_bar=cfg.get("_progress_bar", False),
                        reset_num_timesteps=ckpt is None)
    finally:
        monitor.close()
    return model, record(True)


class MARLPolicy:
    """A trained IPPO/MAPPO actor as ``policy(observations) -> actions`` for the *plain*
    environment's dicts (what :mod:`baselines.study` runs): each agent's RL-mode observation is
    computed by an :class:`RLReadyEnv` mirror of the run's mode; the critic's part of the row is
    zeros (the actor never reads it), so the policy runs with any team size.

    ``MARLPolicy(path)`` (a :func:`train_marl` output directory) or ``MARLPolicy(model=..., config=...)``."""

    def __init__(self, path: str | Path | None = None, *, model: Any = None, config: dict | None = None,
                 name: str | None = None) -> None:
        from stable_baselines3 import PPO

        if path is not None:
            path = Path(path)
            config = json.loads((path / "config.json").read_text())
            model = PPO.load(str(path / "model.zip"), device="cpu", custom_objects={"policy_class": split_policy_class()})
        if model is None or config is None:
            raise ValueError("MARLPolicy needs a model directory or both model= and config=")
        self.model, self.config = model, config
        self.name = name or f"{config['algo']}:{Path(path).name if path is not None else 'model'}"
        over = config["overrides"]
        self.interface = {"action_mode": "normalized", "action_scale": tuple(over["action_scale"]), "dt": over["dt"],
                          "physics_substeps": over["physics_substeps"]}
        self.period = float(over["dt"])
        self.mode = RLMode(**config["mode"])
        self._mirror: RLReadyEnv | None = None
        self._dim = 0

    def reset(self, env: Any) -> None:
        """Bind to ``env`` (a plain :class:`CoopManipEnv` built with :attr:`interface`)."""
        self._mirror = RLReadyEnv(env.config, self.mode)
        self._mirror.env = env  # the mirror reads the observations given to __call__, never the env's truth
        self._agents = list(env.possible_agents)
        self._dim = int(self.model.observation_space.shape[0])

    def __call__(self, observations: dict) -> dict:
        """Deterministic actions, inertial (rotated from the reference frame if the mode says so)."""
        if self._mirror is None:
            raise RuntimeError("MARLPolicy.reset(env) must be called before the policy acts")
        own = self._mirror.observe(observations)
        rows = np.zeros((len(self._agents), self._dim), np.float32)
        d = self._mirror.layout.size
        for i, a in enumerate(self._agents):
            rows[i, :d] = own[a]
        act, _ = self.model.predict(rows, deterministic=True)
        act = np.clip(np.asarray(act, dtype=np.float64), -1.0, 1.0)
        return self._mirror.to_plain({a: act[i] for i, a in enumerate(self._agents)})
