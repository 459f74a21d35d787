"""The shipped controllers (and the scripted reference) act as recorded in tests/data/shipped_actions.npz.

float32 results differ between CPUs, torch kernel paths and library versions by ~1e-6, and a closed loop amplifies
that (5e-5 after a few steps is normal). So the pins are what holds on every machine:
- open loop: the recorded observations of each rollout fed to the controller give the recorded actions, every step,
  to ``ATOL`` (float32 rounding through a few layers is ~1e-6: a 1e-3 change of one weight moves them by more, shown
  by :func:`test_pin_catches_one_weight_changed_by_1e_3`);
- closed loop: the first ``FIRST`` steps to ``ATOL``, and the outcome (distance to the goal after ``STEPS`` steps)
  to ``OUTCOME_ATOL``.

Regenerate the recording (only when a behaviour change is intended): ``python tests/test_shipped_actions.py``.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.checkpoints import SHIPPED, read
from agents.policies.hierarchical import scripted
from segmented_arm_env.views.multiagent import COORDINATOR

pytestmark = pytest.mark.pins  # (numbers recorded on one machine: `make test` runs these again under
# ATEN_CPU_CAPABILITY=default, another kernel path)

DATA = Path(__file__).parent / "data" / "shipped_actions.npz"
PREVIOUS = SHIPPED / "ik_step_dqn.pt"  # the previous shipped hierarchy: a DQN choosing steps toward IK
SEEDS = (0, 1)
STEPS = 30
FIRST = 3  # closed-loop steps pinned to ATOL (step 3 of a local rollout on 8 segments differs by 1e-5 already)
ATOL = 1e-4
OUTCOME_ATOL = 2e-3  # m, the end effector's distance to the goal after STEPS closed-loop steps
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
    "hierarchical_n4_obstacle": ({"kind": "hierarchical", "num_segments": 4}, {"num_segments": 4, "num_obstacles": 1}),
    "apg16_hierarchical_n4_obstacle": ({"checkpoint": str(SHIPPED / "goal_setter_apg16.pt"),
                                        "kind": "hierarchical", "num_segments": 4},
                                       {"num_segments": 4, "num_obstacles": 1}),  # (the default + RL on 4, 8, 16)
    "apg8_hierarchical_n8_obstacle": ({"checkpoint": str(SHIPPED / "goal_setter_apg8.pt"),
                                       "kind": "hierarchical", "num_segments": 8},
                                      {"num_segments": 8, "num_obstacles": 1}),  # (the default + RL on 2, 4, 8)
    "dqn_hierarchical_n4": ({"checkpoint": str(SHIPPED / "goal_setter_dqn_dagger.pt"), "kind": "hierarchical",
                             "num_segments": 4}, {"num_segments": 4}),
    "reward_only_dqn_n4": ({"checkpoint": "reward-only-dqn", "kind": "hierarchical", "num_segments": 4},
                           {"num_segments": 4}),  # (the DQN goal-setter from reward alone)
    "reward_only_apg_n8": ({"checkpoint": "reward-only-apg", "kind": "hierarchical", "num_segments": 8},
                           {"num_segments": 8}),  # (the continuous goal-setter from reward alone)
    "flat_n4": ({"kind": "flat", "num_segments": 4}, {"num_segments": 4}),
    "scripted_n4_world": ("scripted", {"num_segments": 4}),
    "scripted_n4_base": ("scripted", {"num_segments": 4, "subgoal_frame": "base"}),
}


def _setup(name: str, seed: int):
    spec, env_cfg = CASES[name]
    env = sae.parallel_env(terminate_on_success=False, **env_cfg)
    controller = scripted(env) if spec == "scripted" else agents.load(**{"checkpoint": "default", **spec})
    obs, _ = env.reset(seed=seed)
    controller.reset()
    # the local controller's sub-goals: fixed points near the starting tips (world frame)
    offsets = np.random.default_rng(seed).uniform(-0.15, 0.15, (env.num_segments, 3))
    fixed = (env.tip_positions + offsets).astype(np.float32) if spec != "scripted" and spec["kind"] == "local" else None
    return env, controller, obs, fixed


def _act(controller, obs: dict, fixed, agents_: list[str]) -> np.ndarray:
    actions = controller.act(obs)
    if fixed is not None:
        actions[COORDINATOR] = fixed
    return actions, np.concatenate([np.asarray(actions[a], dtype=np.float32).reshape(-1) for a in agents_])


def rollout(name: str, seed: int, steps: int = STEPS) -> dict[str, np.ndarray]:
    """A closed-loop rollout: ``actions`` (T, 9N) of every agent (coordinator_0's tips, then the segments'), one row
    per step; ``obs/AGENT`` (T, D) what each agent observed before acting; ``distance`` (1,) the end effector's
    distance to the goal after the last step."""
    env, controller, obs, fixed = _setup(name, seed)
    out: dict[str, list] = {"actions": [], **{f"obs/{a}": [] for a in env.possible_agents}}
    info = {}
    for _ in range(steps):
        for a in env.possible_agents:
            out[f"obs/{a}"].append(np.asarray(obs[a], dtype=np.float32))
        actions, row = _act(controller, obs, fixed, env.possible_agents)
        out["actions"].append(row)
        obs, _, _, _, info = env.step(actions)
    env.close()
    return {**{k: np.stack(v) for k, v in out.items()},
            "distance": np.array([info[env.possible_agents[-1]]["distance_to_goal"]])}


def replay(name: str, seed: int, recorded: dict[str, np.ndarray], controller=None) -> np.ndarray:
    """The actions of the controller fed the recorded observations of the rollout (open loop), (T, 9N)."""
    env, own, _, fixed = _setup(name, seed)
    controller = controller or own
    controller.reset()
    agents_ = env.possible_agents
    rows = [_act(controller, {a: recorded[f"obs/{a}"][t] for a in agents_}, fixed, agents_)[1]
            for t in range(len(recorded["actions"]))]
    env.close()
    return np.stack(rows)


@pytest.fixture(scope="module")
def recording() -> dict[str, np.ndarray]:
    with np.load(DATA) as data:
        return dict(data)


def _case(recording: dict, name: str, seed: int) -> dict[str, np.ndarray]:
    prefix = f"{name}_s{seed}/"
    return {k[len(prefix):]: v for k, v in recording.items() if k.startswith(prefix)}


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", [n for n, (spec, _) in CASES.items() if spec != "scripted"])
def test_shipped_actions_on_recorded_observations(recording, name, seed):
    """(The scripted reference reads the env itself, not only its observations: it is pinned closed loop.)"""
    recorded = _case(recording, name, seed)
    np.testing.assert_allclose(replay(name, seed, recorded), recorded["actions"], atol=ATOL, rtol=0)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", list(CASES))
def test_shipped_rollout_first_steps_and_outcome(recording, name, seed):
    recorded, got = _case(recording, name, seed), rollout(name, seed)
    np.testing.assert_allclose(got["actions"][:FIRST], recorded["actions"][:FIRST], atol=ATOL, rtol=0)
    np.testing.assert_allclose(got["distance"], recorded["distance"], atol=OUTCOME_ATOL, rtol=0)


def _modules(obj, seen=None):
    """Every torch module a controller holds (its networks), depth first."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, torch.nn.Module):
        yield obj
        return
    for value in getattr(obj, "__dict__", {}).values():
        if hasattr(value, "__dict__") and not isinstance(value, type):
            yield from _modules(value, seen)


@pytest.mark.parametrize("name", ["local_n4", "hierarchical_n4_world", "hierarchical_n4_obstacle", "flat_n4"])
def test_pin_catches_one_weight_changed_by_1e_3(recording, name):
    """The open-loop pin bites: one weight of each network of the controller (its output layer's first) moved by 1e-3
    fails it."""
    recorded = _case(recording, name, 0)
    for k in range(len(list(_modules(_setup(name, 0)[1])))):
        controller = _setup(name, 0)[1]
        net = list(_modules(controller))[k]
        weight = [p for p in net.parameters() if p.ndim == 2][-1]
        with torch.no_grad():
            weight[0, 0] += 1e-3
        got = replay(name, 0, recorded, controller)
        assert np.abs(got - recorded["actions"]).max() > ATOL, (name, k, type(net).__name__)


@pytest.mark.parametrize("path", sorted(SHIPPED.glob("*.pt")), ids=lambda p: p.name)
def test_shipped_provenance_is_portable(path):
    """What a shipped checkpoint records about how it was made names no machine's paths: every file it came from is
    a relative path (the README's commands write them), none absolute or under a scratch folder."""
    data = read(path)
    meta = {k: v for k, v in data.items() if k in ("infos", "info")}
    meta.update({k: v.get("infos", v.get("info")) for k, v in data.items() if isinstance(v, dict) and k == "local"})
    bad = [s for s in _strings(meta) if s.startswith("/") or "scratch" in s]
    assert meta and not bad, bad
    start = data.get("info", {}).get("start")
    assert start is None or Path(start).suffix == ".pt", start  # (a checkpoint, not a number)


def _strings(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list | tuple):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


if __name__ == "__main__":
    torch.set_num_threads(1)  # (as the tests run: conftest.py)
    DATA.parent.mkdir(exist_ok=True)
    arrays = {f"{name}_s{seed}/{k}": v for name in CASES for seed in SEEDS for k, v in rollout(name, seed).items()}
    np.savez_compressed(DATA, **arrays)
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
