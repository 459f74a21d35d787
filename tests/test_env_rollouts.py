"""Every view replays a rollout recorded before the tasks moved into ``segmented_arm_env.tasks``: the same
observations, rewards, terminations, infos and states, step for step.

The actions are drawn from a seeded generator, not from the state, so nothing feeds back but the env's own events.
The single env computes in float64 (Pinocchio, numba): it is pinned to ``ATOL64``; the batched engine computes in
float32, whose rounding differs between CPUs, torch kernel paths and library versions by ~1e-6 per value (5e-6
measured on rewards): it is pinned to ``ATOL32``. :func:`test_pins_catch_one_reward_term` shows both still bite.

Regenerate (only when a behaviour change is intended): ``python tests/test_env_rollouts.py``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import segmented_arm_env as sae
from segmented_arm_env.tasks.base import Task, Term, distance

pytestmark = pytest.mark.pins  # (numbers recorded on one machine: `make test` runs these again under
# ATEN_CPU_CAPABILITY=default, another kernel path)

DATA = Path(__file__).parent / "data" / "env_rollouts.npz"
INFO_KEYS = {"distance_to_goal", "is_success", "physics_unstable", "acting", "decided", "subgoal_distance",
             "subgoal_reached"}  # (the keys of the recording; later ones are checked by their own tests)
STEPS = 40
ATOL64, ATOL32 = 1e-6, 1e-4
PARALLEL = {
    "default": {},
    "sparse_n2": {"num_segments": 2, "reward_mode": "sparse"},
    "progress_base": {"reward_mode": "progress", "subgoal_frame": "base"},
    "discrete_n3": {"num_segments": 3, "coordinator_action": "discrete"},
    "random_subgoals": {"subgoal_source": "random", "reward_mode": "progress", "subgoal_hold": 2,
                        "subgoal_timeout": 7, "action_penalty": 0.1, "hold_penalty": 0.2},
    "absolute_short": {"action_mode": "absolute", "max_cycles": 15, "terminate_on_success": False},
    # (recorded at the servo bandwidth of then, 50 rad/s; the default is 200 since 2026-12)
    "mujoco_n2": {"num_segments": 2, "backend": "mujoco", "frame_skip": 4,
                  "arm": sae.ArmSpec(num_segments=2, segment=sae.SegmentSpec(bandwidth=50.0))},
}
FLAT = {"dense": {}, "sparse_n2": {"num_segments": 2, "reward_mode": "sparse"}}
VEC = {"local": ("LocalSegmentsVecEnv", {}), "local_dense": ("LocalSegmentsVecEnv", {"reward_mode": "dense"}),
       "flat": ("FlatArmVecEnv", {"max_cycles": 12}), "flat_progress": ("FlatArmVecEnv", {"reward_mode": "progress"})}


def _parallel(cfg: dict) -> dict[str, np.ndarray]:
    env = sae.parallel_env(**cfg)
    rng = np.random.default_rng(7)
    out: dict[str, list] = {k: [] for k in ("obs", "reward", "done", "info", "state")}
    obs, _ = env.reset(seed=3)
    for t in range(STEPS):
        if not env.agents:
            obs, _ = env.reset(seed=100 + t)
        actions = {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.segment_agents}
        if cfg.get("coordinator_action") == "discrete":
            actions[sae.COORDINATOR] = int(rng.integers(7))
        else:
            actions[sae.COORDINATOR] = (env.tip_positions + rng.uniform(-0.3, 0.3, (env.num_segments, 3))
                                        ).astype(np.float32) if cfg.get("subgoal_frame") != "base" else \
                rng.uniform(-0.5, 0.5, (env.num_segments, 3)).astype(np.float32)
        if sae.COORDINATOR not in env.possible_agents:  # (random sub-goals: the segments alone; the draw stays)
            del actions[sae.COORDINATOR]
        obs, rewards, term, trunc, infos = env.step(actions)
        agents = env.possible_agents
        out["obs"].append(np.concatenate([obs[a].reshape(-1) for a in agents]))
        out["reward"].append([rewards[a] for a in agents])
        out["done"].append([term[a] for a in agents] + [trunc[a] for a in agents])
        out["info"].append([float(v) for a in agents for k, v in sorted(infos[a].items()) if k in INFO_KEYS])
        out["state"].append(env.state())
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def _flat(cfg: dict) -> dict[str, np.ndarray]:
    env = gym.make("SegmentedArmReach-v0", **cfg)
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=4)
    out: dict[str, list] = {k: [] for k in ("obs", "reward", "done", "info")}
    for t in range(STEPS):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out["obs"].append(np.concatenate([obs[k].reshape(-1) for k in sorted(obs)]))
        out["reward"].append([reward])
        out["done"].append([term, trunc])
        out["info"].append([float(v) for k, v in sorted(info.items()) if k in INFO_KEYS])
        if term or trunc:
            obs, _ = env.reset(seed=200 + t)
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def _vec(name: str, cfg: dict) -> dict[str, np.ndarray]:
    env = getattr(sae, name)(6, num_segments=3, seed=2, **cfg)
    gen = torch.Generator().manual_seed(9)
    out: dict[str, list] = {k: [] for k in ("obs", "critic", "reward", "done", "time_outs")}
    with torch.inference_mode():
        for _ in range(STEPS):
            obs, reward, done, extras = env.step(torch.rand(env.num_envs, env.num_actions, generator=gen) * 2 - 1)
            out["obs"].append(obs["policy"].numpy().reshape(-1))
            # (the critic's extra columns: the arm's state, one copy per arm)
            out["critic"].append(obs["critic"][:: env.num_envs // env.num_arms, obs["policy"].shape[1]:].numpy())
            out["reward"].append(reward.numpy())
            out["done"].append(done.numpy())
            out["time_outs"].append(extras["time_outs"].numpy())
    return {k: np.asarray(v, dtype=np.float32 if k in ("obs", "critic") else np.float64) for k, v in out.items()}


def record() -> dict[str, np.ndarray]:
    arrays = {}
    for case, cfg in PARALLEL.items():
        arrays.update({f"parallel/{case}/{k}": v for k, v in _parallel(cfg).items()})
    for case, cfg in FLAT.items():
        arrays.update({f"flat/{case}/{k}": v for k, v in _flat(cfg).items()})
    for case, (name, cfg) in VEC.items():
        arrays.update({f"vec/{case}/{k}": v for k, v in _vec(name, cfg).items()})
    return arrays


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(DATA) as data:
        return dict(data)


def _check(recorded: dict, prefix: str, got: dict[str, np.ndarray]) -> None:
    atol = ATOL32 if prefix.startswith("vec/") else ATOL64
    for key, value in got.items():
        want = recorded[f"{prefix}/{key}"]
        assert value.shape == want.shape, f"{prefix}/{key}: shape {value.shape} != {want.shape}"
        np.testing.assert_allclose(value, want, rtol=0, atol=atol, err_msg=f"{prefix}/{key}")


def _segments_only(recorded: dict, prefix: str, n: int) -> dict:
    """The recording of an env that had a coordinator agent (recorded first), without it: random sub-goals now
    make the segments all the agents."""
    agents = n + 1
    cut = {"obs": np.s_[:, 6 * n + 8:], "reward": np.s_[:, 1:], "info": np.s_[:, 5:]}
    out = {k: v for k, v in recorded.items() if not k.startswith(prefix)}
    for key in ("obs", "reward", "info", "state"):
        out[f"{prefix}/{key}"] = recorded[f"{prefix}/{key}"][cut[key]] if key in cut else recorded[f"{prefix}/{key}"]
    done = recorded[f"{prefix}/done"]
    out[f"{prefix}/done"] = np.delete(done, [0, agents], axis=1)
    return out


@pytest.mark.parametrize("case", PARALLEL)
def test_parallel_env_replays_recorded_rollout(recorded, case):
    cfg, prefix = PARALLEL[case], f"parallel/{case}"
    got = _parallel(cfg)
    if recorded[f"{prefix}/obs"].shape[1] > got["obs"].shape[1]:  # (recorded with the coordinator agent)
        recorded = _segments_only(recorded, prefix, cfg.get("num_segments", 4))
    _check(recorded, prefix, got)


@pytest.mark.parametrize("case", FLAT)
def test_gymnasium_env_replays_recorded_rollout(recorded, case):
    _check(recorded, f"flat/{case}", _flat(FLAT[case]))


@pytest.mark.parametrize("case", VEC)
def test_vec_env_replays_recorded_rollout(recorded, case):
    torch.set_num_threads(1)
    _check(recorded, f"vec/{case}", _vec(*VEC[case]))


@pytest.mark.parametrize("view", ["parallel", "flat", "vec"])
def test_pins_catch_one_reward_term(recorded, view, monkeypatch):
    """One more reward term, 1e-3 x the distance to the goal, fails each view's pin on its rewards."""
    torch.set_num_threads(1)
    terms = Task.target_terms
    monkeypatch.setattr(Task, "target_terms", lambda self: (*terms(self), Term("extra", 1e-3, distance)))
    if view == "parallel":
        prefix, got = "parallel/default", _parallel({})
    elif view == "flat":
        prefix, got = "flat/dense", _flat({})
    else:
        prefix, got = "vec/flat", _vec("FlatArmVecEnv", {"max_cycles": 12})
    with pytest.raises(AssertionError, match=f"{prefix}/reward"):
        _check(recorded, prefix, got)


if __name__ == "__main__":
    torch.set_num_threads(1)
    np.savez_compressed(DATA, **record())
    print(f"wrote {DATA}")
