"""Multi-agent baselines: MAPPO and IPPO, one shared segment policy on the global reward, no coordinator.

Every segment of every arm is one row of :class:`SegmentsReachVecEnv` (B arms x N segments, as in
``LocalSegmentsVecEnv``), and one rsl-rl PPO policy over all rows is the shared segment policy. A row's actor
input is its segment's :func:`~agents.policies.goal_setter.features` (its angles and tip, the end effector, the goal,
goal - end effector, how many segments follow; all in its own base frame, so the policy runs on any N). Every row
of an arm gets the arm's global reach reward (``reward_mode="dense"``: ``-d + success_bonus * reached``), and
shares its done and time-out. There are no sub-goals and no coordinator. The two differ in the critic only:

- **MAPPO** (``critic="central"``): the row's features plus its arm's global state (``engine.states()``: joint
  angles, tips, goal, episode progress; sized by N);
- **IPPO** (``critic="local"``): the row's own features.

The flat baselines' handicap applies here too (:data:`MARL_ENV`): 400-step episodes and the wider initial action
noise of flat PPO.
"""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from tqdm import tqdm

from segmented_arm_env.views.vec_env import ArmVecEnv, SegmentRows, _check_actions

from ..algorithms.ppo import SegarmRunner, ppo_config
from ..checkpoints import load_checkpoint
from ..policies.goal_setter import FEATURES, field_features

MARL_ENV = {"max_cycles": 400, "reward_mode": "dense"}
CRITICS = {"mappo": "central", "ippo": "local"}  # algorithm -> critic input


def marl_ppo_config(**top) -> dict:
    """The segment policy's PPO config: the local policy's network size, flat PPO's noise and horizon."""
    return ppo_config([128, 128], init_std=0.6, gamma=0.99, **top)


MARL_CFG = marl_ppo_config()


class SegmentsReachVecEnv(SegmentRows, ArmVecEnv):
    """rsl-rl ``VecEnv`` whose rows are the B x N segments of B arms on the global reach task.

    Observation groups: ``policy`` = the segment's features (:data:`~agents.policies.goal_setter.FEATURES` floats);
    ``critic`` = that plus its arm's state (``critic="central"``, MAPPO) or that alone (``"local"``, IPPO).
    Rewards: the arm's global reward on each of its rows; all rows of an arm share its done and time-out, and
    finished arms reset inside ``step()``. ``cfg``: env options over :data:`MARL_ENV`'s ``reward_mode`` (the
    episode length is the env's own unless given).
    """

    def __init__(self, num_envs: int, num_segments: int = 4, device="cpu", seed: int = 0, critic: str = "central",
                 **cfg):
        if critic not in ("central", "local"):
            raise ValueError(f"critic: expected 'central' (MAPPO) or 'local' (IPPO), got {critic!r}")
        cfg.setdefault("reward_mode", MARL_ENV["reward_mode"])
        super().__init__(num_envs, num_segments, device, seed, subgoals=False, **cfg)
        self.critic = critic
        self.num_envs = num_envs * self.num_segments
        self.num_actions = 6

    def get_observations(self) -> TensorDict:
        e, rows = self.engine, self.num_envs
        policy = field_features(self.fields()).reshape(rows, FEATURES)
        critic = policy
        if self.critic == "central":
            state = e.states().to(policy.dtype).repeat_interleave(self.num_segments, dim=0)  # (a copy per row)
            critic = torch.cat([policy, state], dim=1)
        return TensorDict({"policy": policy, "critic": critic}, batch_size=[rows], device=self.device)

    def step(self, actions: torch.Tensor):
        actions = _check_actions(actions, (self.num_envs, 6))
        e, n = self.engine, self.num_segments
        out = e.step(actions.reshape(self.num_arms, n, 6).to(e.dtype))
        done, time_outs, log = self._finish(out)
        extras = {"time_outs": time_outs.repeat_interleave(n), "log": log}
        return self.get_observations(), out.global_reward.repeat_interleave(n), done.repeat_interleave(n), extras


class MarlRunner(SegarmRunner):
    """:class:`SegarmRunner` with a progress bar over the PPO iterations in place of rsl-rl's per-iteration print
    (the TensorBoard logs are unchanged); ``progress=False`` keeps rsl-rl's print."""

    def __init__(self, env, train_cfg: dict, log_dir: str | None, device: str, meta: dict, progress: bool = True,
                 desc: str = "PPO"):
        super().__init__(env, train_cfg, log_dir, device, meta)
        self.progress, self.desc, self._bar = progress, desc, None
        if progress:
            log = self.logger.log

            def quiet_log(*args, **kwargs):
                with contextlib.redirect_stdout(io.StringIO()):
                    log(*args, **kwargs)
                if self._bar is not None:
                    rewards = self.logger.rewbuffer
                    if rewards:
                        self._bar.set_postfix(mean_reward=f"{sum(rewards) / len(rewards):.1f}", refresh=False)
                    self._bar.update(1)

            self.logger.log = quiet_log

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        with tqdm(total=num_learning_iterations, disable=not self.progress, desc=self.desc) as self._bar:
            super().learn(num_learning_iterations, init_at_random_ep_len)
        self._bar = None


def make_runner(algo: str, num_envs: int, num_segments: int, seed: int, log_dir: str | None, device: str = "cpu",
                save_interval: int | None = None, progress: bool = True,
                **env_cfg) -> tuple[MarlRunner, SegmentsReachVecEnv]:
    if algo not in CRITICS:
        raise ValueError(f"algo: expected 'mappo' or 'ippo', got {algo!r}")
    torch.manual_seed(seed)
    env_cfg = {**MARL_ENV, **env_cfg}
    env = SegmentsReachVecEnv(num_envs, num_segments=num_segments, device=device, seed=seed, critic=CRITICS[algo],
                              **env_cfg)
    cfg = marl_ppo_config(seed=seed, save_interval=save_interval or MARL_CFG["save_interval"])
    obs = env.get_observations()
    meta = {"kind": "marl", "algo": algo, "critic": CRITICS[algo], "num_segments_trained": num_segments,
            "num_envs": num_envs, "env_cfg": env_cfg, "actor_cfg": MARL_CFG["actor"],
            "obs_dim": int(obs["policy"].shape[-1]), "critic_obs_dim": int(obs["critic"].shape[-1]),
            "num_actions": 6, "inputs": "agents.policies.goal_setter.features"}
    return MarlRunner(env, cfg, log_dir, device, meta, progress, algo.upper()), env


def train(algo: str = "mappo", num_envs: int = 512, num_segments: int = 4, iterations: int = 61, seed: int = 0,
          log_dir: str | None = "runs/mappo", resume: str | None = None, device: str = "cpu",
          save_interval: int | None = None, progress: bool = True, **env_cfg) -> dict:
    """Train (or resume) MAPPO or IPPO (``algo``) on ``num_envs`` arms; returns the checkpoint path, wall time and
    the arm-steps and segment-samples it took. ``iterations`` x 32 steps x ``num_envs`` arm-steps (the flat PPO
    baseline's count: 61 iterations of 512 arms are its 1M arm-steps). A resumed MAPPO run on another N carries the
    actor only (its critic's input is sized by N)."""
    runner, env = make_runner(algo, num_envs, num_segments, seed, log_dir, device, save_interval, progress,
                              **env_cfg)
    if resume:
        data = load_checkpoint(resume, "marl")
        same = (data["infos"].get("num_segments_trained") == num_segments
                and data["infos"].get("critic") == CRITICS[algo])
        runner.load(resume, None if same else {"actor": True, "iteration": True})
    start = time.time()
    runner.learn(iterations)
    wall = time.time() - start
    path = str(Path(log_dir) / f"model_{runner.current_learning_iteration}.pt") if log_dir is not None else None
    arm_steps = iterations * MARL_CFG["num_steps_per_env"] * env.num_arms
    return {"checkpoint": path, "algo": algo, "wall_time_s": wall, "arm_steps": arm_steps,
            "segment_samples": arm_steps * env.num_segments, "arm_steps_per_s": arm_steps / wall if wall else None,
            "iterations": iterations}


@torch.inference_mode()
def first_episodes(env: SegmentsReachVecEnv, act) -> dict:
    """Run the first episode of every arm of ``env`` with ``act(obs) -> (rows, 6)``: success rate, final error."""
    obs = env.get_observations()
    b, n = env.num_arms, env.num_segments
    done_once = torch.zeros(b, dtype=torch.bool)
    success, final = torch.zeros(b, dtype=torch.bool), torch.zeros(b)
    for _ in range(env.max_episode_length):  # every first episode ends by max_cycles
        obs, _, dones, _ = env.step(act(obs))
        dones = dones.reshape(b, n)[:, 0]
        ended = dones & ~done_once
        success |= ended & env.last_success
        final = torch.where(ended, env.last_distance.float(), final)
        done_once |= dones
    return {"episodes": b, "success_rate": float(success.float().mean()), "mean_final_error": float(final.mean())}
