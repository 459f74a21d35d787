"""DAgger: clone an expert into an rsl-rl ``MLPModel`` actor, which PPO may then fine-tune.

The demonstrations-then-RL recipe (Nair et al. 2018): the student drives, the expert
(:class:`~agents.experts.ik.SegmentIKExpert`) labels every state it visits, the dataset is aggregated and the
actor's mean regressed on it.
"""

from __future__ import annotations

import torch
from tqdm import tqdm

from ..experts.ik import SegmentIKExpert
from .dqn import Ring


def weights(labels: torch.Tensor, small: float = 0.03) -> torch.Tensor:
    """Per-label weights ``1 / (small + |label|_max)``, mean 1: small commands (holding, the last few millimetres)
    matter as much as big ones."""
    w = 1.0 / (small + labels.abs().amax(-1))
    return w / w.mean()


def clone_loss(actor, obs: torch.Tensor, labels: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The weighted squared error of the actor's mean (before clipping) against the expert's actions."""
    pred = actor.mlp(actor.obs_normalizer(obs))
    if actor.distribution is not None:  # (a Gaussian's mean is the MLP's output; a Beta's comes from its two)
        pred = actor.distribution.deterministic_output(pred)
    return (w * ((pred - labels) ** 2).mean(-1)).mean()


def dagger(actor, env, expert: SegmentIKExpert, rounds: int = 30, steps: int = 48, epochs: int = 4,
           batch_size: int = 4096, learning_rate: float = 1e-3, small: float = 0.03, writer=None,
           progress: bool = True) -> list[float]:
    """Clone ``expert`` into ``actor`` (an rsl-rl ``MLPModel``) on ``env`` (``LocalSegmentsVecEnv``, or a list of
    them: arms of several sizes, stepped in turn) by DAgger.

    Round 0 is driven by the expert, later rounds by the student; every visited observation is labelled by the
    expert and kept. After each round the actor's observation normaliser is updated on the new data and its mean
    output regressed on the whole dataset (squared error weighted by ``1 / (small + |label|_max)``, so that the
    small commands that hold a tip still are learnt as precisely as the big ones). Returns each round's loss;
    ``writer`` (TensorBoard) also gets it and the fraction of sub-goals reached in each round's rollout.
    """
    obs_buf, act_buf, losses = [], [], []
    optim = torch.optim.Adam(actor.mlp.parameters(), lr=learning_rate)
    gen = torch.Generator().manual_seed(0)
    envs = list(env) if isinstance(env, (list, tuple)) else [env]
    obs = [e.get_observations() for e in envs]

    def counts() -> tuple[int, int]:
        return (sum(int(e.subgoal_counts()[0].sum()) for e in envs),
                sum(int(e.subgoal_counts()[1].sum()) for e in envs))

    for r in tqdm(range(rounds), disable=not progress, desc="DAgger rounds"):
        new = []
        hits, misses = counts()
        for _ in range(steps):
            for k, e in enumerate(envs):
                local = obs[k]["policy"]
                label = expert.act_on_observations(local.clone().double()).float()
                new.append(local.clone())
                act_buf.append(label)
                with torch.no_grad():
                    action = label if r == 0 else actor(obs[k]).clamp(-1.0, 1.0)
                obs[k], *_ = e.step(action)
        batch = torch.cat(new)
        actor.train()
        actor.update_normalization({"policy": batch})
        obs_buf.append(batch)
        x, y = torch.cat(obs_buf), torch.cat(act_buf)
        w = weights(y, small)
        for _ in range(epochs):
            perm = torch.randperm(x.shape[0], generator=gen)
            total = 0.0
            for i in range(0, x.shape[0], batch_size):
                idx = perm[i : i + batch_size]
                loss = clone_loss(actor, x[idx], y[idx], w[idx])
                optim.zero_grad()
                loss.backward()
                optim.step()
                total += loss.item() * idx.numel()
        actor.eval()
        losses.append(total / x.shape[0])
        if writer is not None:
            now = counts()
            hits, misses = now[0] - hits, now[1] - misses
            writer.add_scalar("dagger/loss", losses[-1], r)
            writer.add_scalar("dagger/subgoal_success", hits / max(1, hits + misses), r)  # round 0: the expert's
            writer.add_scalar("dagger/dataset", x.shape[0], r)
    return losses


class DemonstrationLoss:
    """Seed 003's demonstration term for rsl-rl PPO: a behaviour-cloning loss beside the RL one (Nair et al. 2018),
    annealed to nothing (as in DAPG, Rajeswaran et al. 2018), so that what is left at the end is trained by PPO alone.

    Wraps ``alg.update`` (an rsl-rl ``PPO``): after each PPO update the expert labels ``labels`` random observations of
    the rollout the policy just collected (DAgger's states: the policy drives), they join a ring of ``capacity``, and
    the actor's mean takes ``steps`` Adam steps of :func:`clone_loss` on batches of ``batch_size`` from it, at the
    learning rate ``learning_rate * decay^k`` in the k-th update; below ``floor`` the term is switched off (no more
    labels). ``active`` and ``updates`` (the PPO updates it followed) say where it stands.
    """

    def __init__(self, alg, expert: SegmentIKExpert, learning_rate: float, decay: float = 0.99, steps: int = 8,
                 batch_size: int = 2048, labels: int = 4096, capacity: int = 262144, floor: float = 1e-6,
                 seed: int = 0):
        if not (learning_rate > 0 and 0 < decay <= 1):
            raise ValueError(f"demonstration loss: expected learning_rate > 0 and decay in (0, 1], got "
                             f"{learning_rate!r}, {decay!r}")
        self.alg, self.expert, self.decay, self.floor = alg, expert, decay, floor
        self.steps, self.batch_size, self.labels = steps, batch_size, labels
        self.optim = torch.optim.Adam(alg.actor.mlp.parameters(), lr=learning_rate)
        self.capacity, self.ring = capacity, None
        self.gen = torch.Generator().manual_seed(seed)
        self.ppo_update, alg.update = alg.update, self.update
        self.updates, self.loss = 0, float("nan")

    @property
    def learning_rate(self) -> float:
        return self.optim.param_groups[0]["lr"]

    @property
    def active(self) -> bool:
        return self.learning_rate >= self.floor

    def update(self) -> dict[str, float]:
        losses = self.ppo_update()  # (the rollout stays in the storage after its clear(): only the index resets)
        if not self.active:
            return losses
        obs = self.alg.storage.observations["policy"].flatten(0, 1)
        pick = torch.randint(obs.shape[0], (self.labels,), generator=self.gen).to(obs.device)
        x = obs[pick].clone()
        if self.ring is None:
            self.ring = Ring(self.capacity, obs.device, obs=(x.shape[-1],), label=(6,))
        self.ring.add(x, self.expert.act_on_observations(x.double()).float())
        total = 0.0
        for _ in range(self.steps):
            xb, yb = self.ring.sample(self.batch_size, self.gen)
            loss = clone_loss(self.alg.actor, xb, yb, weights(yb))
            self.optim.zero_grad()
            loss.backward()
            self.optim.step()
            total += loss.item()
        self.loss, self.updates = total / self.steps, self.updates + 1
        for group in self.optim.param_groups:
            group["lr"] *= self.decay
        return {**losses, "demonstration": self.loss}
