"""``check_task``: what a user runs on their own simulator before training on it.

Like ``check_pde`` for a PDE, two layers. :func:`task_definition_failures` builds the task's env
at the training box's corners and the test points and names what the pipeline cannot use (a
factory that fails or returns no gymnasium env, spaces that are not 1-D boxes, an unbounded
action box, spaces that change with ``mu``, names that are not identifiers, a layout that does
not fit); ``train``, ``sweep`` and ``evaluate`` refuse a task that fails it.
:func:`check_task` then runs whole episodes the way the pipeline does and checks that the
observation is float32 of the right shape, that two seeded episodes agree, that the costs are
finite (for the zero action and the largest actions of both signs), that ``mu`` reaches the
env (two parameters, same seed and actions, different observations), and finishes with
gymnasium's ``check_env`` on :class:`~sparsepolicy.envs.task.TaskEnv`. One line per failure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.utils.env_checker import check_env

from sparsepolicy.envs.errors import PDECheckError
from sparsepolicy.envs.task import ExternalTask, TaskEnv

__all__ = ["check_task", "task_definition_failures"]

#: Control steps over which two parameters must give different observations (``mu`` reaches
#: the env when its dynamics differ within these, from one initial state).
MU_STEPS = 10


def _points(task: ExternalTask) -> tuple[np.ndarray, list[str]]:
    space = task.parameters
    mus = [space.train_low, space.train_high, *map(np.asarray, space.test_points.values())]
    return np.array(mus, np.float64), [
        "training box, low corner",
        "training box, high corner",
        *space.test_points,
    ]


def task_definition_failures(task: ExternalTask) -> list[str]:
    """What ``task`` supplies that the pipeline cannot use, one line each (see the module
    docstring); empty when it is fine."""
    failures: list[str] = []
    try:  # reading them builds an env and checks its spaces and the names
        _ = task.n_sensors, task.n_actuators, task.signal_names, task.law_action_names
    except ValueError as err:  # PDEDefinitionError: the factory, the spaces or the names
        return [str(err)]
    if task.layout is not None:
        try:
            task.layout.local_layout(task)
        except ValueError as err:
            failures.append(str(err))
    if task.mu_via == "reset":
        return failures  # one env for every mu: its spaces were read
    expected = task._spaces
    for mu, label in zip(*_points(task), strict=True):
        try:
            env = task.build(mu)
        except ValueError as err:
            failures.append(f"at {label} mu={mu.tolist()}: {err}")
            continue
        spaces = env.observation_space, env.action_space
        env.close()
        if any(a != b for a, b in zip(spaces, expected, strict=True)):
            failures.append(
                f"at {label} mu={mu.tolist()}: the env's spaces {spaces} differ from those at the "
                f"training box's low corner {expected} (the policy needs one shape for every mu)"
            )
    return failures


def require_valid_task(task: ExternalTask) -> None:
    """Refuse a task that fails :func:`task_definition_failures`, before any work.

    Raises:
        PDECheckError: Listing every failure.
    """
    failures = task_definition_failures(task)
    if failures:
        raise PDECheckError(_report(task, failures))


def _report(task: ExternalTask, failures: list[str]) -> str:
    return f"task {task.name!r} failed check_task:\n- " + "\n- ".join(failures)


def _episode(
    task: ExternalTask, mu: np.ndarray, action: float, steps: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Observations ``(T + 1, obs_dim)`` and rewards ``(T,)`` of one seeded episode of a
    constant action (every entry ``action``), until it ends or ``steps``."""
    env = TaskEnv(task, max_episode_steps=steps)
    try:
        obs, _ = env.reset(seed=seed, options={"mu": mu})
        observations, rewards = [obs], []
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(
                np.full(task.n_actuators, action, np.float32)
            )
            observations.append(obs)
            rewards.append(reward)
            if terminated or truncated:
                break
    finally:
        env.close()
    return np.array(observations), np.array(rewards)


def check_task(
    task: ExternalTask | str,
    max_episode_steps: int | None = None,
    constant_actions: Sequence[float] = (0.0, 1.0, -1.0),
) -> list[str]:
    """Check that ``task`` is ready for training; raise with every failure listed.

    Args:
        task: The task, or a registered name / ``"module:Factory"``.
        max_episode_steps: Check shorter episodes than the task's (default: whole episodes).
        constant_actions: The constant actions whose episodes must have finite costs.

    Returns:
        What was checked, a line per check (``sparsepolicy check`` prints them).

    Raises:
        PDECheckError: Naming each failed check (and the parameter and action it failed at).
    """
    if isinstance(task, str):
        from sparsepolicy.envs.registry import pde_entry  # the registry imports the task module

        task = pde_entry(task).pde
    require_valid_task(task)
    mus, labels = _points(task)
    steps = max_episode_steps or task.max_episode_steps
    failures: list[str] = []
    checked = [
        f"definition: make builds a gymnasium env with a 1-D observation box of "
        f"{task.n_sensors} entries and a bounded action box of {task.n_actuators} at "
        f"{len(mus)} parameters ({'; '.join(labels)}), the names are identifiers"
    ]
    for value in constant_actions:
        name = "zero action" if value == 0 else f"all {value:+g}"
        for mu, label in zip(mus, labels, strict=True):
            try:
                first = _episode(task, mu, value, steps, seed=0)
                again = _episode(task, mu, value, steps, seed=0)
            except Exception as err:  # the user's env, or a cost that is not finite
                failures.append(f"{name} at {label} mu={mu.tolist()}: {type(err).__name__}: {err}")
                continue
            if not all(np.array_equal(a, b) for a, b in zip(first, again, strict=True)):
                failures.append(
                    f"{name} at {label} mu={mu.tolist()}: two episodes with the same seed differ "
                    "(the env is not deterministic given reset(seed=))"
                )
        checked.append(
            f"{name}: two seeded episodes of up to {steps} control steps at each parameter: "
            "the same, every cost finite"
        )
    # mu reaches the env: the env's own entries differ between the box's corners
    short = min(MU_STEPS, steps)
    try:
        low, high = (_episode(task, mu, 0.0, short, seed=0)[0] for mu in mus[:2])
        if low.dtype != np.float32 or low.shape[1] != task.obs_dim:
            failures.append(
                f"observation: expected float32 (., {task.obs_dim}), got {low.dtype} {low.shape}"
            )
        own = slice(0, task.n_sensors)
        if low.shape == high.shape and np.array_equal(low[:, own], high[:, own]):
            failures.append(
                f"mu does not reach the env: at mu={mus[0].tolist()} and mu={mus[1].tolist()} "
                f"(the training box's corners) the same seed and actions give the same "
                f"observations for {len(low) - 1} control steps; check mu_via={task.mu_via!r}"
                + (" (reset(options={'mu': mu}))" if task.mu_via != "make" else " (make(mu))")
            )
    except Exception:  # already named by the episodes above
        pass
    checked.append(
        f"mu reaches the env: the training box's corners give different observations within "
        f"{short} control steps of the zero action"
    )
    try:
        check_env(TaskEnv(task, max_episode_steps=max_episode_steps), skip_render_check=True)
    except Exception as err:  # gymnasium raises assertion and other errors
        failures.append(f"gymnasium check_env: {type(err).__name__}: {err}")
    if failures:
        raise PDECheckError(_report(task, failures))
    return [*checked, "gymnasium's check_env on its TaskEnv"]
