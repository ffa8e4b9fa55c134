"""The product's own PDEs reached only through gymnasium, as a user's simulator would be: known
answers for the external-task path (it must give the native path's numbers)."""

import functools

from sparsepolicy.envs import ExternalTask, ParametricPDEEnv, TaskLayout, pde_entry


def black_box(name: str) -> ExternalTask:
    """The registered PDE ``name`` as an external task: one ``ParametricPDEEnv`` per sub-env,
    the parameter in at every reset (``options={"mu": mu}``), its cost from ``info``, and the
    PDE's own layout of 3-sensor windows (so that the shared laws and models run on it)."""
    entry = pde_entry(name)
    pde = entry.pde
    local = pde.local_layout(3)
    return ExternalTask(
        functools.partial(ParametricPDEEnv, name),  # importable in a worker process
        pde.parameters,
        max_episode_steps=entry.episode_steps,
        name=f"{name}-black-box",
        mu_via="reset",
        observation_has_mu=True,  # its observation ends with the scaled parameter already
        cost="state_cost",
        action_cost="action_cost",
        alpha=pde.alpha,  # the learner's reward is -(c1 + alpha c2), as natively
        layout=TaskLayout(
            local.sensor_windows,
            local.window_names,
            local.parameters.weights,
            local.parameters.names,
            local.parameters.descriptions,
        ),
    )


ks_black_box = black_box("ks")
cdr_black_box = black_box("cdr")
