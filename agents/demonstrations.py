"""Demonstrations for the local policy: a batched IK expert, and DAgger to clone it into the rsl-rl actor.

The expert is the classical answer to a segment's local task: solve damped-least-squares IK for the sub-goal
(warm-started at the current angles; when that stalls at a joint limit, from a fixed set of restart
configurations, keeping the converged solution nearest to the current angles) and move straight there in joint
space at the rate limit. It reaches every random sub-goal, and at its sub-goal it stands still: the two things
PPO on the progress reward does not learn (it stalls in joint-limit local minima and keeps drifting in the null
space, benchmarks/RESULTS.md). ``dagger`` clones it into the same rsl-rl ``MLPModel`` actor PPO then fine-tunes
(the demonstrations-then-RL recipe of ``../shared/seeds/004``): the student drives, the expert labels every state
it visits, the dataset is aggregated and the actor's mean regressed on it.
"""

from __future__ import annotations

import torch
from tqdm import tqdm

from segmented_arm_env import task
from segmented_arm_env.spec import SegmentSpec
from segmented_arm_env.torch_kinematics import TorchSegmentFK


class SegmentIKExpert:
    """Batched IK expert of one segment on the torch FK: ``act(q (M, 6), target (M, 3)) -> (M, 6)`` actions.

    ``target`` is the sub-goal in the segment's base frame; the action is a ``delta`` command in ``[-1, 1]``
    (``max_joint_step`` per unit), pointing straight at the chosen IK solution.
    """

    def __init__(self, segment: SegmentSpec, max_joint_step: float = 0.1, restarts: int = 15, iters: int = 30,
                 damping: float = 0.05, tol: float = 1e-3, device="cpu", seed: int = 0):
        self.dtype = torch.float64
        self.fk = TorchSegmentFK(segment, device, self.dtype)
        self.lo = torch.as_tensor(segment.lower, dtype=self.dtype, device=device)
        self.hi = torch.as_tensor(segment.upper, dtype=self.dtype, device=device)
        gen = torch.Generator().manual_seed(seed)
        self.seeds = (self.lo.cpu() + torch.rand(restarts, 6, generator=gen, dtype=self.dtype)
                      * (self.hi - self.lo).cpu()).to(device)
        self.max_joint_step, self.iters, self.damping, self.tol = max_joint_step, iters, damping, tol

    def tip(self, q: torch.Tensor) -> torch.Tensor:
        return self.fk.rotation_translation(q)[1]

    def _jacobian(self, q: torch.Tensor, eps: float = 1e-7) -> tuple[torch.Tensor, torch.Tensor]:
        """(M, 3, 6) tip Jacobian by forward differences (one batched FK call), and the tips (M, 3)."""
        m = q.shape[0]
        qs = q[None].repeat(7, 1, 1)
        idx = torch.arange(6, device=q.device)
        qs[idx + 1, :, idx] += eps
        p = self.tip(qs.reshape(7 * m, 6)).reshape(7, m, 3)
        return ((p[1:] - p[:1]) / eps).permute(1, 2, 0), p[0]

    def _dls(self, q: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """DLS IK within the joint limits from ``q``: solutions (M, 6) and their tip errors (M,)."""
        reg = torch.eye(3, dtype=self.dtype, device=q.device) * self.damping**2
        for _ in range(self.iters):
            jac, tip = self._jacobian(q)
            jt = jac.transpose(1, 2)
            dq = (jt @ torch.linalg.solve(jac @ jt + reg, (target - tip)[..., None]))[..., 0]
            dq = dq / (dq.abs().amax(-1, keepdim=True) / 0.3).clamp(min=1.0)
            q = torch.minimum(torch.maximum(q + dq, self.lo), self.hi)
        return q, (target - self.tip(q)).norm(dim=-1)

    def solve(self, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """(M, 6) IK solutions: from ``q`` if that converges, else the converged restart nearest to ``q``."""
        q, target = q.to(self.dtype), target.to(self.dtype)
        sol, err = self._dls(q, target)
        stuck = torch.nonzero(err >= self.tol)[:, 0]
        if stuck.numel():
            m, k = stuck.numel(), self.seeds.shape[0]
            starts = self.seeds[None].expand(m, k, 6).reshape(m * k, 6)
            x, e = self._dls(starts, target[stuck, None].expand(m, k, 3).reshape(m * k, 3))
            x, e = x.reshape(m, k, 6), e.reshape(m, k)
            dist = (x - q[stuck, None]).norm(dim=-1)
            best = torch.where(e < self.tol, dist, 1e3 + e).argmin(-1)
            pick = x[torch.arange(m, device=q.device), best]
            better = e.gather(1, best[:, None])[:, 0] < err[stuck]
            sol[stuck] = torch.where(better[:, None], pick, sol[stuck])
        return sol

    def act(self, q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        delta = self.solve(q, target) - q.to(self.dtype)
        scale = (delta.abs().amax(-1, keepdim=True) / self.max_joint_step).clamp(min=1.0)
        return (delta / scale / self.max_joint_step).to(q.dtype)

    def act_on_observations(self, obs: torch.Tensor) -> torch.Tensor:
        """Actions from segment observations (K, D) (their joint angles and sub-goals: ``task.SEGMENT_FIELDS``)."""
        f = task.SEGMENT_FIELDS
        return self.act(obs[:, f["q"]], obs[:, f["subgoal"]])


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
        return (sum(int(e.engine.subgoal_hits.sum()) for e in envs),
                sum(int(e.engine.subgoal_misses.sum()) for e in envs))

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
