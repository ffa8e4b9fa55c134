"""Training runs: collection from the batched vector env, TD3 updates, logs, checkpoints, resume.

A run is a sequence of *rounds*: ``num_envs`` episodes collected in lockstep (random actions
during warm-up, the deterministic policy plus Gaussian noise after), then the gradient steps of
the schedule. Checkpoints are taken between rounds and hold everything the next round depends
on (networks, optimisers, replay buffer, every RNG state), so a resumed run continues exactly as
an uninterrupted one would: its metrics are bit-identical (tested).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sparsepolicy._atomic import atomic_write_text
from sparsepolicy.agents import ALGORITHMS, OFF_POLICY, ReplayBuffer, Rollout
from sparsepolicy.envs import make_vec
from sparsepolicy.experiments.config import AGENTS, ENVS, TrainConfig
from sparsepolicy.experiments.evaluate import EVAL_SEED, evaluation_sets, run_policy
from sparsepolicy.experiments.runs import CsvLog, load_checkpoint, save_checkpoint, write_json
from sparsepolicy.policies import PolynomialLibrary, distill_policy, make_actor, save_actor

__all__ = ["METRICS", "build_agent", "observation_names", "train"]

METRICS = [
    "episode",
    "round",
    "return",
    "c1",
    "alpha_c2",
    "active_terms",
    "critic_loss",
    "actor_loss",
    "updates",
    "env_steps",
]
EVAL_COLUMNS = ["episode", "set", "noise", "index", "mu", "return", "c1", "alpha_c2", "blowup"]


def observation_names(pde) -> list[str]:
    """``m1..m_Ns`` then the parameter names (the policy's variables)."""
    return [f"m{i + 1}" for i in range(pde.n_sensors)] + list(pde.parameters.names)


def build_agent(config: TrainConfig, pde):
    """The agent of ``config.agent`` for ``pde`` (TD3, DDPG, SAC or PPO), seeded by
    ``config.seed``."""
    spec = AGENTS[config.agent]
    names = observation_names(pde)
    seen = list(range(len(names))) if spec["observe_mu"] else list(range(pde.n_sensors))
    obs_dim, act_dim = len(seen), pde.n_actuators
    hyper = config.algorithm_config
    torch.manual_seed(config.seed)
    if spec["actor"] == "mlp":
        actor = make_actor(
            "mlp",
            obs_dim=obs_dim,
            act_dim=act_dim,
            hidden_sizes=hyper.actor_hidden,
            normalize_inputs=getattr(hyper, "normalize", False),
            init_bound=spec.get("init_bound"),
        )
    else:
        library = PolynomialLibrary(obs_dim, degree=config.degree, input_names=names[:obs_dim])
        actor = make_actor(
            "sparse_polynomial",
            obs_dim=obs_dim,
            act_dim=act_dim,
            library=library,
            sparsity=spec["sparsity"],
            l0_penalty=config.l0_penalty,
            l1_penalty=config.l1_penalty,
        )
    indices = None if spec["observe_mu"] else seen
    agent_cls, _ = ALGORITHMS[config.algorithm]
    return agent_cls(actor, obs_dim, act_dim, hyper, seed=config.seed, observation_indices=indices)


class _Run:
    """State of one training run (what a checkpoint holds, plus the open logs)."""

    def __init__(self, config: TrainConfig, run_dir: Path):
        self.config, self.dir = config, run_dir
        env_id = ENVS[config.env]
        self.env = make_vec(
            env_id,
            config.num_envs,
            autoreset_mode="Disabled",
            max_episode_steps=config.max_episode_steps,
        )
        self.pde = self.env.pde
        self.agent = build_agent(config, self.pde)
        self.buffer = ReplayBuffer(
            self.env.control.obs_dim, self.pde.n_actuators, config.buffer_size
        )
        self.rng = np.random.default_rng(config.seed)
        self.round = 0
        self.metrics = CsvLog(run_dir / "metrics.csv", METRICS)
        self.evals = CsvLog(run_dir / "eval.csv", EVAL_COLUMNS)
        self.eval_sets = evaluation_sets(self.pde.parameters, config.eval_episodes)
        self.distilled: torch.nn.Module | None = None

    @property
    def episodes_done(self) -> int:
        return self.round * self.config.num_envs

    # ------------------------------------------------------------------------- checkpoint
    def checkpoint(self) -> None:
        save_checkpoint(
            self.dir / "checkpoint.pt",
            {
                "round": self.round,
                "agent": self.agent.state_dict(),
                "buffer": {k: torch.from_numpy(v) for k, v in self.buffer.state_dict().items()},
                "numpy_rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "config": self.config.to_dict(),
            },
        )

    def restore(self) -> None:
        state = load_checkpoint(self.dir / "checkpoint.pt")
        if state["config"] != self.config.to_dict():
            raise ValueError(f"checkpoint in {self.dir} was written with a different config")
        self.round = int(state["round"])
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict({k: v.numpy() for k, v in state["buffer"].items()})
        self.rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        # Rows written after the checkpoint will be written again, identically.
        self.metrics.truncate_after("episode", self.episodes_done)
        self.evals.truncate_after("episode", self.episodes_done)

    # ---------------------------------------------------------------------------- rounds
    def collect(self) -> dict[str, float]:
        """One round of ``num_envs`` lockstep episodes, then the round's learning.

        Off-policy agents store the transitions in the replay buffer and take the schedule's
        gradient steps; on-policy agents (PPO) learn from the round's rollout itself.
        """
        cfg, env = self.config, self.env
        on_policy = cfg.algorithm not in OFF_POLICY
        warmup = not on_policy and self.episodes_done < cfg.warmup_episodes
        seed = cfg.seed * 1_000_003 + self.round * cfg.num_envs
        obs, _ = env.reset(seed=seed)
        normalize = getattr(cfg.algorithm_config, "normalize", False)
        if normalize and not warmup and not self.agent.normalization_fitted:
            n = len(self.buffer)
            self.agent.fit_normalization(self.buffer.obs[:n], self.buffer.reward[:n])
        alive = np.ones(cfg.num_envs, dtype=bool)
        ret, c1, c2, steps = (np.zeros(cfg.num_envs) for _ in range(4))
        updates: list[dict[str, float]] = []
        rollout: list[tuple[np.ndarray, ...]] = []
        while alive.any():
            if warmup:
                action = self.rng.uniform(-1, 1, (cfg.num_envs, self.pde.n_actuators))
                action = action.astype(np.float32)
            elif on_policy:
                sample, log_prob = self.agent.explore(obs, self.rng)
                action = np.clip(sample, -1.0, 1.0)
            else:
                action = self.agent.act(obs, self.rng)
            next_obs, reward, terminated, truncated, info = env.step(action)
            if on_policy:
                ended = terminated | truncated
                rollout.append((obs, sample, log_prob, reward, next_obs, terminated, ended, alive))
            else:
                rows = np.flatnonzero(alive)
                self.buffer.add(
                    obs[rows], action[rows], reward[rows], next_obs[rows], terminated[rows]
                )
            ret += np.where(alive, reward, 0.0)
            c1 += np.where(alive, info["state_cost"], 0.0)
            c2 += np.where(alive, info["action_cost"], 0.0)
            steps += alive
            alive = alive & ~(terminated | truncated)  # a new array: the rollout keeps the old
            obs = next_obs
            if cfg.schedule == "step" and not warmup and not on_policy:
                updates += [self._update() for _ in range(cfg.updates_per_step)]
        if on_policy:
            columns = (np.stack(column) for column in zip(*rollout, strict=True))
            updates.append(self.agent.learn(Rollout(*columns)))
        elif cfg.schedule == "episode" and not warmup:
            updates += [self._update() for _ in range(cfg.updates_per_episode * cfg.num_envs)]
        self.round += 1
        losses = {
            k: float(np.mean([u[k] for u in updates if k in u]))
            for k in ("critic_loss", "actor_loss")
            if any(k in u for u in updates)
        }
        return {
            "episode": self.episodes_done,
            "round": self.round,
            "return": float(ret.mean()),
            "c1": float((c1 / steps).mean()),
            "alpha_c2": float((self.pde.alpha * c2 / steps).mean()),
            "active_terms": int(self.agent.actor.active_terms().count),
            "critic_loss": losses.get("critic_loss", ""),
            "actor_loss": losses.get("actor_loss", ""),
            "updates": self.agent.updates,
            "env_steps": int(steps.sum()),
        }

    def _update(self) -> dict[str, float]:
        return self.agent.update(self.buffer.sample(self.agent.config.batch_size, self.rng))

    def evaluate(self) -> list[dict[str, Any]]:
        """The protocol of SPEC section 4 on the current policy."""
        rows = []
        policy = self.policy  # deterministic: no rng, deterministic gates
        for set_name, mu in self.eval_sets.items():
            for noise in (0.0, self.config.eval_noise):
                result = run_policy(
                    ENVS[self.config.env],
                    policy,
                    mu,
                    noise,
                    self.config.max_episode_steps,
                    EVAL_SEED,
                )
                for i in range(mu.shape[0]):
                    rows.append(
                        {
                            "episode": self.episodes_done,
                            "set": set_name,
                            "noise": noise,
                            "index": i,
                            "mu": " ".join(f"{m:.6g}" for m in mu[i]),
                            "return": float(result["return"][i]),
                            "c1": float(result["c1"][i]),
                            "alpha_c2": float(result["alpha_c2"][i]),
                            "blowup": int(result["blowup"][i]),
                        }
                    )
        self.evals.append(rows)
        return rows

    def policy(self, obs: np.ndarray) -> np.ndarray:
        """The run's deterministic policy: the agent's, or once distilled, the fitted law's."""
        if self.distilled is None:
            return self.agent.act(obs)
        with torch.no_grad():
            return self.distilled(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    def distill(self) -> int:
        """Fit the trained (teacher) policy with a sparse polynomial law (SINDy-RL's recipe).

        Deterministic teacher rollouts on every training-grid parameter give the (observation,
        action) pairs; ``distill_policy`` fits one law per actuator with the agent's ``distill``
        method. The teacher is kept as ``teacher.safetensors``, the fit report as
        ``distillation.json``; from then on the run's policy (final evaluation,
        ``actor.safetensors``, ``equations.txt``) is the law.

        Returns:
            The law's active-term count.
        """
        spec, pde = AGENTS[self.config.agent], self.pde
        if not spec["observe_mu"]:
            raise ValueError("distillation needs a teacher that observes mu")
        observations, actions = [], []

        def recording_teacher(obs: np.ndarray) -> np.ndarray:
            action = self.agent.act(obs)
            observations.append(obs)
            actions.append(action)
            return action

        grid = pde.parameters.grid_points()
        run_policy(
            ENVS[self.config.env],
            recording_teacher,
            grid,
            0.0,
            self.config.max_episode_steps,
            EVAL_SEED,
        )
        save_actor(self.agent.actor, self.dir / "teacher.safetensors")
        library = PolynomialLibrary(
            self.agent.obs_dim, degree=self.config.degree, input_names=observation_names(pde)
        )
        law, report = distill_policy(
            np.concatenate(observations),
            np.concatenate(actions),
            library,
            spec["distill"],
            seed=self.config.seed,
        )
        write_json(self.dir / "distillation.json", report.to_dict())
        self.distilled = law
        return int(law.active_terms().count)

    def write_policy(self) -> None:
        actor = self.agent.actor if self.distilled is None else self.distilled
        save_actor(actor, self.dir / "actor.safetensors")
        if hasattr(actor, "equations"):
            scales = dict(
                zip(
                    self.pde.parameters.names,
                    (1 / s for s in self.pde.parameters.obs_scale),
                    strict=True,
                )
            )
            atomic_write_text(
                self.dir / "equations.txt", str(actor.equations(physical=scales)) + "\n"
            )


def train(
    config: TrainConfig,
    run_dir: str | Path,
    resume: bool = False,
    on_round: Callable[[dict[str, Any]], None] | None = None,
    stop_after_rounds: int | None = None,
) -> Path:
    """Train (or resume) one run in ``run_dir``.

    Args:
        config: The run's configuration.
        run_dir: Output directory (created).
        resume: Continue from ``run_dir/checkpoint.pt`` (the config must match).
        on_round: Called with each round's metrics row (progress display).
        stop_after_rounds: Stop after this many rounds in this call (tests of resume).

    Returns:
        The run directory.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    if resume:
        stored = TrainConfig.from_dict(json.loads((run_dir / "config.json").read_text()))
        if stored != config:
            raise ValueError(f"{run_dir} holds a run with a different config; resume with its own")
    elif (run_dir / "checkpoint.pt").exists():
        raise ValueError(f"{run_dir} already holds a run; pass resume=True or pick a new --out")
    write_json(run_dir / "config.json", config.to_dict())
    run = _Run(config, run_dir)
    if resume and (run_dir / "checkpoint.pt").exists():
        run.restore()
    total_rounds = -(-config.episodes // config.num_envs)
    rounds_this_call = 0
    start = time.perf_counter()
    board = _tensorboard(run_dir / "tb", purge_step=run.episodes_done)
    while run.round < total_rounds:
        row = run.collect()
        done = run.round == total_rounds
        if done and "distill" in AGENTS[config.agent]:
            row["active_terms"] = run.distill()
        run.metrics.append([row])
        if board is not None:
            for key in ("return", "c1", "alpha_c2", "active_terms", "critic_loss", "actor_loss"):
                if row[key] != "":
                    board.add_scalar(f"train/{key}", row[key], row["episode"])
        if (config.eval_every and run.episodes_done % config.eval_every < config.num_envs) or done:
            rows = run.evaluate()
            if board is not None:
                for (set_name, noise), group in _groups(rows).items():
                    tag = f"eval/{set_name}{'_noisy' if noise else ''}"
                    for key in ("return", "c1", "alpha_c2"):
                        value = float(np.mean([r[key] for r in group]))
                        board.add_scalar(f"{tag}/{key}", value, row["episode"])
        if (
            config.checkpoint_every
            and run.episodes_done % config.checkpoint_every < config.num_envs
        ) or done:
            run.write_policy()
            run.checkpoint()
        if on_round is not None:
            on_round({**row, "wall_time": time.perf_counter() - start})
        rounds_this_call += 1
        if stop_after_rounds is not None and rounds_this_call >= stop_after_rounds:
            break
    if board is not None:
        board.close()
    return run_dir


def _groups(rows: list[dict[str, Any]]) -> dict[tuple[str, float], list[dict[str, Any]]]:
    out: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["set"], r["noise"]), []).append(r)
    return out


def _tensorboard(path: Path, purge_step: int):
    """A TensorBoard writer if ``tensorboard`` is installed (``pip install sparsepolicy[tb]``).

    ``purge_step`` drops events a crashed run wrote after its last checkpoint.
    """
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(path), purge_step=purge_step or None)
