"""Where a local policy misses its sub-goals, and what its joints are doing there.

    python benchmarks/studies/local_misses.py CKPT [CKPT ...] [--arms 512] [--num-segments 8] [--seed 777]

The local protocol's logic on the batched engine: every segment of ``--arms`` arms gets one random sub-goal in its
base frame from the reset pose and has 40 steps to come within 0.05 m of it. For the missed ones: how far the
sub-goal is from the segment's base, how many joints end at a limit and push into it, how often the raw command
leaves [-1, 1], and whether plain DLS IK from the start pose (:class:`agents.experts.ik.SegmentIKExpert`, no restarts)
would have converged there.
"""

import argparse

import torch

from agents.checkpoints import policy_from_checkpoint
from agents.experts.ik import SegmentIKExpert
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

BANDS = (0.0, 0.4, 0.6, 0.8, 1.01)


def misses(checkpoint: str, arms: int, n: int, seed: int, steps: int = 40) -> dict:
    policy, _ = policy_from_checkpoint(checkpoint, "cpu")
    env = LocalSegmentsVecEnv(arms, num_segments=n, seed=seed, max_cycles=200, subgoal_timeout=1000,
                              subgoal_hold=1000, goal_tolerance=0.05)
    e, obs = env.engine, env.get_observations()
    goal = e.subgoal_local.reshape(-1, 3).clone()
    reached = torch.zeros(goal.shape[0], dtype=torch.bool)
    with torch.inference_mode():
        for _ in range(steps):
            obs, *_ = env.step(policy(obs).clamp(-1.0, 1.0))
            reached |= env.last_subgoal_distance.reshape(-1) < 0.05
        raw = policy(obs).reshape(-1, 6)  # (the command it gives where it ended)
    q, miss = e.q.reshape(-1, 6), ~reached
    radius = goal.norm(dim=-1)
    lo, hi = (torch.as_tensor(b, dtype=q.dtype) for b in (e.cfg.arm.segment.lower, e.cfg.arm.segment.upper))
    at_limit = (q < lo + 0.02) | (q > hi - 0.02)  # (within 0.02 rad of either limit)
    pushing = at_limit & (torch.sign(raw) == torch.sign(q - (lo + hi) / 2))
    expert = SegmentIKExpert(e.cfg.arm.segment, e.cfg.max_joint_step)
    _, err = expert._dls(torch.zeros(int(miss.sum()), 6, dtype=torch.float64), goal[miss].double())
    bands = {f"{lo:.1f}-{hi:.1f} m": (int(((radius >= lo) & (radius < hi)).sum()),
                                      float(miss[(radius >= lo) & (radius < hi)].float().mean()))
             for lo, hi in zip(BANDS[:-1], BANDS[1:], strict=True)}
    return {"success": float(reached.float().mean()), "subgoals": goal.shape[0], "missed_by_distance": bands,
            "joints_at_limit": tuple(float(at_limit[m].sum(1).float().mean()) for m in (miss, reached)),
            "pushing_into_limit": float(pushing[miss].sum() / at_limit[miss].sum().clamp(min=1)),
            "raw_beyond_1": float((raw[miss].abs() > 1).float().mean()),
            "dls_from_start_converges": float((err < 1e-3).double().mean())}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--arms", type=int, default=512)
    p.add_argument("--num-segments", type=int, default=8)
    p.add_argument("--seed", type=int, default=777)
    args = p.parse_args()
    torch.set_num_threads(1)
    for ck in args.checkpoints:
        r = misses(ck, args.arms, args.num_segments, args.seed)
        print(f"{ck}: {r['success']:.2%} of {r['subgoals']} sub-goals reached")
        print("  missed, by the sub-goal's distance from the segment's base:",
              ", ".join(f"{k}: {m:.1%} of {c}" for k, (c, m) in r["missed_by_distance"].items()))
        lim = r["joints_at_limit"]
        print(f"  joints at a limit at the end: {lim[0]:.2f} of 6 (missed) / {lim[1]:.2f} (reached); "
              f"of those (missed), pushing into the limit {r['pushing_into_limit']:.1%}; raw commands beyond [-1, 1] "
              f"{r['raw_beyond_1']:.1%}; DLS from the start pose converges on {r['dls_from_start_converges']:.1%} "
              f"of the missed")
