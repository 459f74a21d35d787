"""DAgger: clone an expert into an rsl-rl ``MLPModel`` actor, which PPO may then fine-tune.

The demonstrations-then-RL recipe (Nair et al. 2018): the student drives, the expert
(:class:`~agents.experts.ik.SegmentIKExpert`) labels every state it visits, the dataset is aggregated and the
actor's mean regressed on it.
"""

from __future__ import annotations

import torch
from tqdm import tqdm

from ..experts.ik import SegmentIKExpert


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
        # relative accuracy: small commands (holding, the last few millimetres) matter as much as big ones
        w = 1.0 / (small + y.abs().amax(-1))
        w = w / w.mean()
        for _ in range(epochs):
            perm = torch.randperm(x.shape[0], generator=gen)
            total = 0.0
            for i in range(0, x.shape[0], batch_size):
                idx = perm[i : i + batch_size]
                pred = actor.mlp(actor.obs_normalizer(x[idx]))
                loss = (w[idx] * ((pred - y[idx]) ** 2).mean(-1)).mean()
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
