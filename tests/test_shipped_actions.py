"""The shipped controllers (and the scripted reference) act exactly as recorded in tests/data/shipped_actions.npz.

Regenerate the recording (only when a behaviour change is intended): ``python tests/test_shipped_actions.py``.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.checkpoints import SHIPPED
from agents.policies.hierarchical import scripted
from segmented_arm_env.multiagent import COORDINATOR

DATA = Path(__file__).parent / "data" / "shipped_actions.npz"
PREVIOUS = SHIPPED / "hierarchical_ik_dqn.pt"  # the previous shipped hierarchy: a DQN choosing steps toward IK
SEEDS = (0, 1)
STEPS = 30
# name -> (load kwargs or "scripted", env kwargs); episodes run on after success
CASES = {
    "local_n4": ({"kind": "local", "num_segments": 4}, {"num_segments": 4}),
    "local_n8": ({"kind": "local", "num_segments": 8}, {"num_segments": 8}),
    "local_ppo_demo_n8": ({"checkpoint": str(SHIPPED / "local_ppo_demo.pt"), "kind": "local", "num_segments": 8},
                          {"num_segments": 8}),
    "hierarchical_n1_world": ({"kind": "hierarchical", "num_segments": 1}, {"num_segments": 1}),
    "hierarchical_n4_world": ({"kind": "hierarchical", "num_segments": 4}, {"num_segments": 4}),
    "hierarchical_n8_world": ({"kind": "hierarchical", "num_segments": 8}, {"num_segments": 8}),
    "hierarchical_n4_base": ({"kind": "hierarchical", "num_segments": 4, "subgoal_frame": "base"},
                             {"num_segments": 4, "subgoal_frame": "base"}),
    "hierarchical_n8_base": ({"kind": "hierarchical", "num_segments": 8, "subgoal_frame": "base"},
                             {"num_segments": 8, "subgoal_frame": "base"}),
    "previous_hierarchical_n4_world": ({"checkpoint": str(PREVIOUS), "kind": "hierarchical", "num_segments": 4},
                                       {"num_segments": 4}),
    "clone_local_hierarchical_n4_obstacle": ({"checkpoint": str(SHIPPED / "hierarchical_clone_local.pt"),
                                              "kind": "hierarchical", "num_segments": 4},
                                             {"num_segments": 4, "num_obstacles": 1}),
    "hierarchical_n4_obstacle": ({"kind": "hierarchical", "num_segments": 4}, {"num_segments": 4, "num_obstacles": 1}),
    "apg16_hierarchical_n4_obstacle": ({"checkpoint": str(SHIPPED / "hierarchical_apg16.pt"),
                                        "kind": "hierarchical", "num_segments": 4},
                                       {"num_segments": 4, "num_obstacles": 1}),  # (the default + RL on 4, 8, 16)
    "apg8_hierarchical_n8_obstacle": ({"checkpoint": str(SHIPPED / "hierarchical_apg8.pt"),
                                       "kind": "hierarchical", "num_segments": 8},
                                      {"num_segments": 8, "num_obstacles": 1}),  # (the default + RL on 2, 4, 8)
    "flat_n4": ({"kind": "flat", "num_segments": 4}, {"num_segments": 4}),
    "scripted_n4_world": ("scripted", {"num_segments": 4}),
    "scripted_n4_base": ("scripted", {"num_segments": 4, "subgoal_frame": "base"}),
}


def _controller(spec, env):
    if spec == "scripted":
        return scripted(env)
    return agents.load(**{"checkpoint": "default", **spec})


def rollout(name: str, seed: int) -> np.ndarray:
    """(T, 9N) actions of every agent (coordinator_0's tips, then the segments'), one row per step."""
    spec, env_cfg = CASES[name]
    env = sae.parallel_env(terminate_on_success=False, **env_cfg)
    controller = _controller(spec, env)
    obs, _ = env.reset(seed=seed)
    controller.reset()
    # the local controller's sub-goals: fixed points near the starting tips (world frame)
    offsets = np.random.default_rng(seed).uniform(-0.15, 0.15, (env.num_segments, 3))
    fixed = (env.tip_positions + offsets).astype(np.float32)
    rows = []
    for _ in range(STEPS):
        if not env.agents:
            break
        actions = controller.act(obs)
        if spec != "scripted" and spec["kind"] == "local":
            actions[COORDINATOR] = fixed
        rows.append(np.concatenate([np.asarray(actions[a], dtype=np.float32).reshape(-1)
                                    for a in env.possible_agents]))
        obs, *_ = env.step(actions)
    env.close()
    return np.stack(rows)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", list(CASES))
def test_shipped_actions_unchanged(name, seed):
    recorded = np.load(DATA)[f"{name}_s{seed}"]
    np.testing.assert_allclose(rollout(name, seed), recorded, atol=1e-6, rtol=0)


def _strings(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list | tuple):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


@pytest.mark.parametrize("path", sorted(SHIPPED.glob("*.pt")), ids=lambda p: p.name)
def test_shipped_provenance_is_portable(path):
    """What a shipped checkpoint records about how it was made names no machine's paths: every file it came from is
    a relative path (the README's commands write them), none absolute or under a scratch folder."""
    data = torch.load(path, map_location="cpu", weights_only=False)
    meta = {k: v for k, v in data.items() if k in ("infos", "info")}
    meta.update({k: v.get("infos", v.get("info")) for k, v in data.items() if isinstance(v, dict) and k == "local"})
    bad = [s for s in _strings(meta) if s.startswith("/") or "scratch" in s]
    assert meta and not bad, bad
    start = data.get("info", {}).get("start")
    assert start is None or Path(start).suffix == ".pt", start  # (a checkpoint, not a number)


if __name__ == "__main__":
    torch.set_num_threads(1)  # (as the tests run: conftest.py)
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **{f"{name}_s{seed}": rollout(name, seed) for name in CASES for seed in SEEDS})
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
