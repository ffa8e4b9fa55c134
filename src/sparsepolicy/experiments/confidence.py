"""Interval estimates over seeds, probabilities of improvement and verdicts.

The estimators of Agarwal et al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS
2021; their library ``rliable``), on this project's scores: a score matrix holds c1 of one
agent on one test set and noise, one row per run (seed) and one column per task (an entry of
the set: its parameter, initial state and noise seed are the same for every run). Lower c1 is
better.

- :func:`aggregate_mean` and :func:`aggregate_iqm` (the interquartile mean: the mean of the
  middle half of all run x task scores, robust to one failed seed);
- :func:`interval`: a percentile confidence interval from the bootstrap over runs;
- :func:`probability_of_improvement`: ``P(X < Y)`` per task (the Mann-Whitney statistic over
  the pairs of runs, ties counted half) averaged over the tasks, with
  :func:`improvement_interval` from the bootstrap of both matrices independently;
- :func:`verdict`: the one rule that turns that interval into yes / no / undecided;
- :func:`performance_profile`: the fraction of run x task scores at or below each threshold.

The bootstrap is stratified as the data are: each (agent, set, noise) cell is its own stratum,
and within it a run's row is drawn whole. ``rliable`` draws each task's runs independently,
right where every task is trained on its own (Atari games), wrong here, where one seed's policy
plays every entry of a set: its scores share that seed's luck, and resampling them apart
narrows the interval (measured in the tests: 57% coverage for a nominal 95%, against 90%
for whole rows). ``rliable`` is not a dependency either way: it needs ``arch``, ``pandas``,
``seaborn`` and ``absl-py`` for a few array operations, and it draws from a global random
state; these are seeded, so a report's intervals are the same on every rerun.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "BOOTSTRAP_REPS",
    "CONFIDENCE",
    "PAPER_CLAIMS",
    "VERDICT_COLUMNS",
    "aggregate_iqm",
    "aggregate_mean",
    "improvement_interval",
    "interval",
    "performance_profile",
    "probability_of_improvement",
    "score_matrices",
    "verdict",
    "verdicts",
]

#: Bootstrap replicates of every interval.
BOOTSTRAP_REPS = 2000
#: The confidence level of every interval.
CONFIDENCE = 0.95
#: The bootstrap's seed: a report's intervals do not move between reruns.
_BOOTSTRAP_SEED = 0

#: The paper's comparisons, ``(X, Y, claim)``: "X beats Y" (lower c1), each judged on both test
#: sets, clean and noisy, where both agents ran; the tuned DNN and proportional feedback (one
#: law, no seeds: ``results.baseline_rows``) are this project's own baselines, and the shared
#: law's claims are the paper's question where a law per actuator cannot be built (64 jets),
#: and whether ``--preset fast``'s gradient trainer (``l0-local-apg@fast`` in a study) finds a
#: better shared law than TD3.
PAPER_CLAIMS = (
    ("l0-poly-td3", "td3", "the L0 law beats the DNN"),
    ("l0-poly-td3", "l1-poly-td3", "L0 beats L1"),
    ("l1-poly-td3", "td3", "the L1 law beats the DNN"),
    ("l0-poly-td3", "td3-no-param", "the L0 law beats the DNN blind to the parameter"),
    ("td3", "td3-no-param", "observing the parameter helps the DNN"),
    ("l0-poly-td3", "td3-tuned", "the L0 law beats the tuned DNN"),
    ("l0-poly-td3", "feedback", "the L0 law beats proportional feedback"),
    ("l0-local-td3", "td3", "the shared L0 law beats the DNN"),
    ("l0-local-td3", "td3-tuned", "the shared L0 law beats the tuned DNN"),
    ("l0-local-td3", "td3-tuned-local", "the shared L0 law beats the tuned DNN, local critic"),
    ("l0-local-td3", "feedback", "the shared L0 law beats proportional feedback"),
    ("l0-local-apg", "l0-local-td3", "the shared law by gradients beats TD3's"),
)


#: The columns of a :func:`verdicts` row (``verdicts.csv``).
VERDICT_COLUMNS = [
    "claim",
    "x",
    "y",
    "env",
    "set",
    "noise",
    "runs_x",
    "runs_y",
    "p",
    "low",
    "high",
    "verdict",
]


def aggregate_mean(scores: np.ndarray) -> np.ndarray:
    """The mean of ``(..., runs, tasks)`` score matrices: the mean over seeds of each seed's
    mean over the set, the number every table has shown."""
    return np.mean(scores, axis=(-2, -1))


def aggregate_iqm(scores: np.ndarray) -> np.ndarray:
    """The interquartile mean of ``(..., runs, tasks)`` score matrices: the mean of the
    scores between their 25th and 75th percentiles, all runs and tasks pooled (``rliable``'s
    IQM, ``scipy.stats.trim_mean(scores, 0.25, axis=None)``)."""
    scores = np.asarray(scores, dtype=float)
    flat = np.sort(scores.reshape(*scores.shape[:-2], -1), axis=-1)
    cut = int(0.25 * flat.shape[-1])
    return flat[..., cut : flat.shape[-1] - cut].mean(axis=-1)


def _resample(scores: np.ndarray, rng: np.random.Generator, reps: int) -> np.ndarray:
    """``reps`` bootstrap copies of a ``(runs, tasks)`` matrix, ``(reps, runs, tasks)``: runs
    drawn with replacement, each one's row whole (its tasks were played by one policy)."""
    picks = rng.integers(0, scores.shape[0], size=(reps, scores.shape[0]))
    return scores[picks]


def _percentiles(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(replicates, [tail, 100 - tail])
    return float(low), float(high)


def interval(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray] = aggregate_mean,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
    seed: int = _BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """The ``confidence`` percentile interval of ``statistic`` (:func:`aggregate_mean`,
    :func:`aggregate_iqm`: any function of the trailing ``(runs, tasks)`` axes) over the
    bootstrap of the runs of ``scores`` ``(runs, tasks)``. One run gives the point itself:
    there is nothing to resample."""
    copies = _resample(np.asarray(scores, dtype=float), np.random.default_rng(seed), reps)
    return _percentiles(statistic(copies), confidence)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``P(X < Y)``: for each task the probability that a run of ``x`` scores lower (better)
    than a run of ``y``, ties counted half (the Mann-Whitney U statistic over all pairs of
    runs, divided by their number), averaged over the tasks.

    Args:
        x: ``(runs_x, tasks)`` scores of X.
        y: ``(runs_y, tasks)`` scores of Y, the same tasks in the same order.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape[1:] != y.shape[1:]:
        raise ValueError(f"x and y must score the same tasks; got {x.shape} and {y.shape}")
    return float(_improvement(x, y))


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(X < Y)`` of ``(..., runs_x, tasks)`` and ``(..., runs_y, tasks)`` scores, over
    every pair of runs on each task (ties half), averaged: one value per leading index."""
    pairs_x, pairs_y = x[..., :, None, :], y[..., None, :, :]  # (..., runs_x, runs_y, tasks)
    return ((pairs_x < pairs_y) + 0.5 * (pairs_x == pairs_y)).mean(axis=(-3, -2, -1))


def improvement_interval(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
    seed: int = _BOOTSTRAP_SEED,
) -> tuple[float, float, float]:
    """:func:`probability_of_improvement` of ``x`` over ``y`` and its ``confidence``
    percentile interval, the runs of each matrix bootstrapped independently of the other's.

    Returns:
        ``(p, low, high)``.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    rng = np.random.default_rng(seed)
    copies = _improvement(_resample(x, rng, reps), _resample(y, rng, reps))
    return (probability_of_improvement(x, y), *_percentiles(copies, confidence))


def verdict(low: float, high: float) -> str:
    """The rule for every claim "X beats Y": ``"yes"`` when the interval of ``P(X < Y)`` lies
    above 0.5, ``"no"`` when it lies below (Y beats X), else ``"undecided"``."""
    if low > 0.5:
        return "yes"
    if high < 0.5:
        return "no"
    return "undecided"


def performance_profile(
    scores: np.ndarray,
    thresholds: np.ndarray,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
    seed: int = _BOOTSTRAP_SEED,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fraction of run x task scores at or below each threshold (lower c1 is better), and
    its pointwise ``confidence`` band from the bootstrap over runs.

    Returns:
        ``(fraction, low, high)``, each of the shape of ``thresholds``.
    """
    scores = np.asarray(scores, dtype=float)
    thresholds = np.asarray(thresholds, dtype=float)
    fraction = (scores.ravel()[:, None] <= thresholds[None]).mean(axis=0)
    copies = _resample(scores, np.random.default_rng(seed), reps).reshape(reps, -1)
    per_copy = (copies[:, :, None] <= thresholds[None, None]).mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(per_copy, [tail, 100 - tail], axis=0)
    return fraction, low, high


def score_matrices(
    rows: Sequence[dict[str, Any]], key: str = "c1"
) -> dict[tuple, tuple[list, np.ndarray]]:
    """The ``(runs, tasks)`` matrix of ``key`` per ``(env, agent, policy, set, noise)`` of
    result rows (``results.COLUMNS``), with its runs' seeds: a row per seed (sorted), a column
    per entry ``index`` of the set (sorted).

    Raises:
        ValueError: Two runs of one group were not evaluated on the same entries (a score
            matrix needs every run on every task).
    """
    groups: dict[tuple, dict[Any, dict[int, float]]] = {}
    for r in rows:
        group = (r["env"], r["agent"], r["policy"], r["set"], r["noise"])
        groups.setdefault(group, {}).setdefault(r["seed"], {})[int(r["index"])] = float(r[key])
    out = {}
    for group, by_seed in groups.items():
        seeds = sorted(by_seed, key=str)
        tasks = sorted(by_seed[seeds[0]])
        for seed in seeds:
            if sorted(by_seed[seed]) != tasks:
                raise ValueError(
                    f"{group[1]} on {group[0]} ({group[3]}, noise {group[4]:g}): seed {seed} was "
                    f"evaluated on entries {sorted(by_seed[seed])}, seed {seeds[0]} on {tasks}"
                )
        out[group] = (seeds, np.array([[by_seed[s][t] for t in tasks] for s in seeds]))
    return out


def verdicts(
    rows: Sequence[dict[str, Any]],
    policy: str = "selected",
    claims: Sequence[tuple[str, str, str]] = PAPER_CLAIMS,
) -> list[dict[str, Any]]:
    """Each claim "X beats Y" on each test set and noise of result rows where both agents ran
    (``policy``'s rows; c1): ``{claim, x, y, env, set, noise, runs_x, runs_y, p, low, high,
    verdict}``, in ``claims`` order.

    Raises:
        ValueError: The two agents of a claim were evaluated on sets of other sizes.
    """
    matrices = score_matrices([r for r in rows if r["policy"] == policy])
    cells = sorted({(g[0], g[3], g[4]) for g in matrices})
    out = []
    for x, y, claim in claims:
        for env, set_name, noise in cells:
            a, b = (
                matrices.get((env, x, policy, set_name, noise)),
                matrices.get((env, y, policy, set_name, noise)),
            )
            if a is None or b is None:
                continue
            if a[1].shape[1] != b[1].shape[1]:  # the probability pairs the entries
                raise ValueError(
                    f"{x} and {y} on {env} ({set_name}, noise {noise:g}) were evaluated on sets "
                    f"of other sizes ({a[1].shape[1]} and {b[1].shape[1]} entries): runs of "
                    "different studies (presets with other eval_episodes) cannot be compared; "
                    "keep each study in its own directory"
                )
            p, low, high = improvement_interval(a[1], b[1])
            out.append(
                {
                    "claim": claim,
                    "x": x,
                    "y": y,
                    "env": env,
                    "set": set_name,
                    "noise": noise,
                    "runs_x": len(a[0]),
                    "runs_y": len(b[0]),
                    "p": p,
                    "low": low,
                    "high": high,
                    "verdict": verdict(low, high),
                }
            )
    return out
