"""The product's own KS reached only through gymnasium, as a user's simulator would be: a
known answer for the external-task path (it must give the native path's numbers)."""

from sparsepolicy.envs import KS_PARAMETERS, ExternalTask, ParametricPDEEnv


def make_ks():
    """One KS env; the parameter goes in at every reset (options={"mu": mu})."""
    return ParametricPDEEnv("ks")


ks_black_box = ExternalTask(
    make_ks,
    KS_PARAMETERS,
    max_episode_steps=1000,
    name="ks-black-box",
    mu_via="reset",
    observation_has_mu=True,  # its observation ends with mu / 10 already
    cost="state_cost",
    action_cost="action_cost",
    alpha=0.1,  # KS's: the learner's reward is -(c1 + 0.1 c2), as natively
)
