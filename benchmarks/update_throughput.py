"""TD3 gradient steps per second of each agent at batch 256, against TD3 as it is usually
written and as the authors wrote it.

Two baselines run in the same process, on the same shapes:

- *straightforward*: two separate critic MLPs, the replay sample converted from numpy every
  step, the Polyak update as a Python loop over parameters, and for the polynomial actor the
  220 monomials computed in numpy one column at a time, before one gated linear layer;
- *authors' structure* (the strongest fair baseline, from the description of their code):
  the same TD3, and for the polynomial actor scikit-learn's ``PolynomialFeatures`` on every
  actor forward (numpy, outside autograd) and one gated ``Linear(220, 1)`` per actuator, each
  with its own hard-concrete gates.

Then what stacking seeds would save: a twin-critic step of 4 seeds in one batched matmul
against one seed's, per seed. Then the physical limit: the FLOPs of one update
(``torch.utils.flop_counter``, forward and backward matmuls, averaged over the policy delay)
against this core's matmul peak, measured in the same run on the update's own shapes
(256 x 256 x 256), in fp32 and in bf16. Their ratio is
the fastest that update can be at that precision; ``x authors' limit`` is how far ahead of the
authors' structure that floor would put it.

    python benchmarks/update_throughput.py [--repeats 5] [--steps 100] [--device cuda]
        [--precisions float32] [--profile]

``--device`` puts our agents (and the peak's matmuls) on that device; the baselines stay on the
CPU, where the authors' structure computes its features.

``--profile`` prints, before the timings, the ``torch.profiler`` table of where 100 updates of
``td3`` and ``l0-poly-td3`` spend their time (self CPU time per op, the top rows), so a change
to the update can be judged op by op.

bf16 rows run the critics' and the DNN actor's hidden layers in bf16 (``critic_precision`` and
``actor_precision``; ``auto`` picks them where the CPU has AMX, see ``sparsepolicy._hardware``).
(``PolynomialFeatures`` needs scikit-learn, part of the ``dev`` extra.)
"""

from __future__ import annotations

import argparse
import copy
import itertools
import statistics
import time

import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from sparsepolicy._hardware import cpu_description
from sparsepolicy._threads import set_threads
from sparsepolicy.agents import ReplayBuffer, StackedQ
from sparsepolicy.agents.critics import critic_step
from sparsepolicy.envs import KuramotoSivashinsky
from sparsepolicy.experiments import preset
from sparsepolicy.experiments.build import build_agent
from sparsepolicy.policies import HardConcreteGate, PolynomialLibrary

OBS, ACT, BATCH = 9, 8, 256


def filled_buffer(obs_dim: int = OBS, act_dim: int = ACT, n: int = 20_000) -> ReplayBuffer:
    """A replay buffer of ``n`` random transitions."""
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(obs_dim, act_dim, n)
    buf.add(
        rng.normal(size=(n, obs_dim)),
        rng.uniform(-1, 1, (n, act_dim)),
        rng.normal(size=n),
        rng.normal(size=(n, obs_dim)),
        np.zeros(n),
    )
    return buf


class NumpyFeatureActor(nn.Module):
    """Gated polynomial actor whose features are computed in numpy, outside autograd."""

    def __init__(self, powers: np.ndarray):
        super().__init__()
        self.powers = powers
        self.coefficients = nn.Parameter(torch.randn(powers.shape[0], ACT) * 0.01)
        self.gate = HardConcreteGate((powers.shape[0], ACT))

    def features(self, obs: np.ndarray) -> torch.Tensor:
        columns = [np.prod(obs**p, axis=1) for p in self.powers]  # one monomial at a time
        return torch.from_numpy(np.stack(columns, axis=1).astype(np.float32))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.features(obs.numpy()) @ (self.coefficients * self.gate()))

    def regularization_loss(self) -> torch.Tensor:
        return 5e-4 * self.gate.expected_l0()


class GatedHead(nn.Module):
    """One actuator's law in the authors' structure: a ``Linear(n_features, 1)`` whose weights
    carry their own hard-concrete gates."""

    def __init__(self, n_features: int):
        super().__init__()
        self.linear = nn.Linear(n_features, 1)
        self.gate = HardConcreteGate((1, n_features))

    def forward(self, theta: torch.Tensor) -> torch.Tensor:
        return nn.functional.linear(theta, self.linear.weight * self.gate(), self.linear.bias)


class AuthorsPolyActor(nn.Module):
    """The authors' polynomial actor: scikit-learn's ``PolynomialFeatures`` on every forward
    (numpy, outside autograd), then one gated ``Linear(220, 1)`` per actuator."""

    def __init__(self):
        super().__init__()
        from sklearn.preprocessing import PolynomialFeatures

        self.features = PolynomialFeatures(degree=3).fit(np.zeros((1, OBS)))
        n_features = self.features.n_output_features_  # 220
        self.heads = nn.ModuleList(GatedHead(n_features) for _ in range(ACT))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        theta = self.features.transform(obs.detach().numpy())
        theta = torch.tensor(theta, dtype=torch.float32)
        return torch.tanh(torch.cat([head(theta) for head in self.heads], dim=1))

    def regularization_loss(self) -> torch.Tensor:
        return 5e-4 * sum(head.gate.expected_l0() for head in self.heads)


def mlp(sizes):
    layers = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class StraightforwardTD3:
    """TD3 as usually written: separate critics, per-step conversions, Python Polyak loop."""

    def __init__(self, actor: nn.Module):
        self.actor, self.actor_target = actor, copy.deepcopy(actor)
        self.q1, self.q2 = mlp([OBS + ACT, 256, 256, 1]), mlp([OBS + ACT, 256, 256, 1])
        self.q1_target, self.q2_target = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        self.actor_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], 3e-4)
        self.it = 0

    def update(self, buf: ReplayBuffer, rng: np.random.Generator) -> None:
        idx = rng.integers(0, len(buf), BATCH)
        obs = torch.tensor(buf.obs[idx])
        action = torch.tensor(buf.action[idx])
        reward = torch.tensor(buf.reward[idx]).unsqueeze(1)
        next_obs = torch.tensor(buf.next_obs[idx])
        not_done = 1 - torch.tensor(buf.terminated[idx]).unsqueeze(1)
        with torch.no_grad():
            noise = (torch.randn_like(action) * 0.2).clamp(-0.5, 0.5)
            next_action = (self.actor_target(next_obs) + noise).clamp(-1, 1)
            sa = torch.cat([next_obs, next_action], 1)
            target = reward + not_done * 0.99 * torch.min(self.q1_target(sa), self.q2_target(sa))
        sa = torch.cat([obs, action], 1)
        loss = nn.functional.mse_loss(self.q1(sa), target) + nn.functional.mse_loss(
            self.q2(sa), target
        )
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        self.it += 1
        if self.it % 2 == 0:
            actor_loss = -self.q1(torch.cat([obs, self.actor(obs)], 1)).mean()
            actor_loss = actor_loss + self.actor.regularization_loss()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            for net, target_net in (
                (self.q1, self.q1_target),
                (self.q2, self.q2_target),
                (self.actor, self.actor_target),
            ):
                for p, tp in zip(net.parameters(), target_net.parameters(), strict=True):
                    tp.data.copy_(0.005 * p.data + 0.995 * tp.data)


def rate(update, steps: int) -> float:
    for _ in range(5):
        update()
    start = time.perf_counter()
    for _ in range(steps):
        update()
    return steps / (time.perf_counter() - start)


def update_flops(update) -> float:
    """Matmul FLOPs of one update, averaged over two (one actor step per policy delay of 2)."""
    counter = FlopCounterMode(display=False)
    with counter:
        update()
        update()
    return counter.get_total_flops() / 2


def matmul_peak(dtype: torch.dtype, device: str = "cpu", n: int = 256, steps: int = 100) -> float:
    """FLOP/s of one core (or the device) on the critics' widest product in ``dtype``: a
    batched matmul of two ``n x n`` layers on ``n`` samples (``bmm``, as ``StackedQ`` takes
    it)."""
    a, b = (torch.randn(2, n, n, dtype=dtype, device=device) for _ in range(2))
    out = torch.empty(2, n, n, dtype=dtype, device=device)
    for _ in range(5):
        torch.bmm(a, b, out=out)
    start = time.perf_counter()
    for _ in range(steps):
        torch.bmm(a, b, out=out)
    out.sum().item()  # waits for an accelerator to finish
    return 2 * 2 * n**3 * steps / (time.perf_counter() - start)


def critic_step_ms(n_seeds: int, device: str, steps: int) -> float:
    """Milliseconds per seed of one twin-critic step for ``n_seeds`` seeds stacked into one
    ``StackedQ`` (``2 n_seeds`` networks, one batched matmul per layer, one Adam step): what
    training seeds together could save per seed, before writing it."""
    critic = StackedQ(OBS, ACT, (256, 256), n_critics=2 * n_seeds).to(device)
    optimizer = torch.optim.Adam(critic.parameters(), lr=3e-4, fused=True)
    obs, action = torch.randn(BATCH, OBS, device=device), torch.rand(BATCH, ACT, device=device)
    target = torch.randn(BATCH, device=device)

    def step() -> None:
        critic_step(critic, optimizer, obs, action, target)

    return 1000 / rate(step, steps) / n_seeds


def profile_table(update, steps: int = 100, rows: int = 12) -> str:
    """The ``torch.profiler`` table of ``steps`` updates (after 10 unprofiled), by self CPU."""
    from torch.profiler import ProfilerActivity, profile

    for _ in range(10):
        update()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            update()
    table = prof.key_averages().table(
        sort_by="self_cpu_time_total", row_limit=rows, max_name_column_width=40
    )
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--device", default="cpu", help="where our agents learn")
    parser.add_argument(
        "--precisions", default="float32,bfloat16", help="comma-separated critic precisions"
    )
    parser.add_argument("--profile", action="store_true", help="print the profiler tables")
    args = parser.parse_args()
    dtypes = {"float32": torch.float32, "bfloat16": torch.bfloat16}
    precisions = args.precisions.split(",")
    if not precisions or not set(precisions) <= set(dtypes):
        parser.error(f"--precisions must be a comma-separated subset of {list(dtypes)}")
    set_threads(1)
    pde, buf = KuramotoSivashinsky(), filled_buffer()
    powers = PolynomialLibrary(OBS, degree=3).powers.numpy()
    ours = {}
    for name in ("td3", "td3-no-param", "l0-poly-td3", "l1-poly-td3"):
        for precision in precisions:
            td3 = {"critic_precision": precision, "actor_precision": precision}
            cfg = preset("default", "ks", agent=name, td3=td3)
            agent, rng = build_agent(cfg, pde).to(args.device), np.random.default_rng(0)
            label = name if precision == "float32" else f"{name} (bf16)"
            ours[label] = lambda a=agent, r=rng: a.update(buf.sample(BATCH, r, a.device))
    if args.profile:
        for name in ("td3", "l0-poly-td3"):
            print(f"torch.profiler, 100 updates of {name} (self CPU time per op):")
            print(profile_table(ours[name]))
    baselines = {  # (agent family, kind) -> the baseline's update
        ("td3", "straightforward"): mlp([OBS, 256, 256, ACT]).append(nn.Tanh()),
        ("l0-poly-td3", "straightforward"): NumpyFeatureActor(powers),
        ("l0-poly-td3", "authors"): AuthorsPolyActor(),
    }
    for key, actor in baselines.items():
        if not hasattr(actor, "regularization_loss"):
            actor.regularization_loss = lambda: torch.zeros(())
        td3, rng = StraightforwardTD3(actor), np.random.default_rng(0)
        baselines[key] = lambda t=td3, r=rng: t.update(buf, r)
    # the authors' DNN TD3 is the straightforward one (an MLP actor, the same TD3 structure)
    baselines[("td3", "authors")] = baselines[("td3", "straightforward")]
    rows = {
        **ours,
        **{f"{a} ({k})": fn for (a, k), fn in baselines.items() if k != "authors" or a != "td3"},
    }
    flops = {name: update_flops(fn) for name, fn in rows.items()}
    results = {name: [] for name in rows}
    peaks = {dtypes[p]: [] for p in precisions}
    for _ in range(args.repeats):  # interleaved, so machine noise hits every row alike
        for name, fn in rows.items():
            results[name].append(rate(fn, args.steps))
        for dtype, values in peaks.items():
            values.append(matmul_peak(dtype, args.device))
    median = {name: statistics.median(values) for name, values in results.items()}
    peak = {dtype: statistics.median(values) for dtype, values in peaks.items()}
    median["td3 (authors)"] = median["td3 (straightforward)"]
    print(f"TD3 updates/s at batch {BATCH}, KS dims, 1 torch thread; median of {args.repeats}")
    print(f"CPU: {cpu_description()}; our agents on {args.device}, the baselines on the CPU\n")
    print(f"{'agent':<30}{'updates/s':>10}{'ms/update':>11}{'x straightf.':>14}{'x authors':>11}")
    for name in results:
        family = name.split(" ")[0]
        ours_row = name in ours and family in ("td3", "l0-poly-td3")
        ratios = "".join(
            f"{median[name] / median[f'{family} ({kind})']:>{width}.2f}x" if ours_row else ""
            for kind, width in (("straightforward", 13), ("authors", 10))
        )
        print(f"{name:<30}{median[name]:>10.1f}{1000 / median[name]:>11.2f}{ratios}")

    stacked = {
        k: statistics.median(
            critic_step_ms(k, args.device, args.steps) for _ in range(args.repeats)
        )
        for k in (1, 4)
    }
    print(
        f"\nSeeds stacked: a twin-critic step costs {stacked[1]:.2f} ms per seed alone and "
        f"{stacked[4]:.2f} ms per seed with 4 seeds in one batched matmul "
        f"({stacked[1] / stacked[4]:.2f}x)"
    )
    peaks_text = ", ".join(f"{v / 1e9:.1f} GFLOP/s in {str(k)[6:]}" for k, v in peak.items())
    print(f"\nPhysical limit: one core's matmul peak here (bmm of 2 x 256^3): {peaks_text}")
    print(f"{'agent':<30}{'MFLOP/update':>13}{'GFLOP/s':>9}{'of peak':>9}{'floor ms':>10}", end="")
    print(f"{'x authors limit':>17}")
    for name in results:
        family = name.split(" ")[0]
        dtype = torch.bfloat16 if name.endswith("(bf16)") else torch.float32
        floor = flops[name] / peak[dtype]
        limit = ""
        if name in ours and family in ("td3", "l0-poly-td3"):
            limit = f"{1 / floor / median[f'{family} (authors)']:>16.2f}x"
        achieved = flops[name] * median[name]
        print(
            f"{name:<30}{flops[name] / 1e6:>13.0f}{achieved / 1e9:>9.1f}"
            f"{100 * achieved / peak[dtype]:>8.0f}%{1000 * floor:>10.2f}{limit}"
        )


if __name__ == "__main__":
    main()
