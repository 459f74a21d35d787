"""The DQN coordinator, the hierarchical controller, the planners and the extend experiment (smoke sizes)."""

import json
import math

import numpy as np
import pytest
import torch

import agents
import agents.policies.goal_setter
import segmented_arm_env as sae
from agents.algorithms.dqn import DQNConfig, epsilon
from agents.checkpoints import SHIPPED, load_checkpoint, read
from agents.cli import main
from agents.experiments import extend
from agents.experts.fabrik import fabrik, span_range, waypoint
from agents.experts.ik import IKPlanner
from agents.policies.goal_setter import LearnedGoalSetter
from agents.policies.ik_step import STEPS, IKStepDQN
from agents.train.ik_step_dqn import train
from segmented_arm_env.views.decision_env import DecisionVecEnv
from segmented_arm_env.views.multiagent import COORDINATOR
from segmented_arm_env.views.vec_env import LocalSegmentsVecEnv

PREVIOUS_IK_DQN = SHIPPED / "ik_step_dqn.pt"

TINY = DQNConfig(num_arms=8, env_steps=40, learning_starts=16, batch_size=16, target_update=10, eps_decay=20)


@pytest.fixture(scope="module")
def coordinator_checkpoint(tmp_path_factory):
    return train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path_factory.mktemp("dqn")), progress=False)


def test_dqn_smoke_training_round_trip(coordinator_checkpoint, tmp_path):
    result = coordinator_checkpoint
    # even while exploring, the steps toward IK plans reach: 6-15 episodes ended in 40 steps, all of them successes,
    # measured (seeds 0-3)
    assert math.isfinite(result["final_loss"]) and result["episodes"] >= 3 and result["train_success_last_200"] >= 0.6
    data = load_checkpoint(result["checkpoint"], "coordinator")
    assert data["env_steps"] == TINY.env_steps and data["num_segments"] == 2
    assert data["steps_table"] == list(STEPS)
    again = train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path), resume=result["checkpoint"],
                  progress=False)
    assert load_checkpoint(again["checkpoint"], "coordinator")["env_steps"] == 2 * TINY.env_steps
    coord = IKStepDQN(result["checkpoint"])
    tips, goal = torch.zeros(3, 2, 3), torch.ones(3, 3)
    assert coord.act(tips, goal, 2.0).shape == (3,)
    with pytest.raises(ValueError, match="num_segments"):
        coord.act(torch.zeros(3, 4, 3), goal, 4.0)


def test_epsilon_schedules():
    lin, exp = DQNConfig(eps_decay=100), DQNConfig(eps_decay=100, eps_schedule="exponential")
    assert epsilon(lin, 0) == 1.0 and epsilon(lin, 100) == pytest.approx(0.05) and epsilon(lin, 50) > 0.5
    assert epsilon(exp, 0) == 1.0 and 0.05 < epsilon(exp, 100) < epsilon(exp, 50) < 1.0
    with pytest.raises(ValueError, match="eps_schedule"):
        DQNConfig(eps_schedule="cosine")


def test_hierarchical_controller_plays_every_agent(coordinator_checkpoint):
    controller = agents.load(coordinator_checkpoint["checkpoint"], kind="hierarchical", num_segments=2)
    env = sae.parallel_env(num_segments=2, max_cycles=30)
    obs, _ = env.reset(seed=3)
    controller.reset()
    while env.agents:
        actions = controller.act(obs)
        assert set(actions) == set(env.agents)
        assert actions[COORDINATOR].shape == (2, 3)
        obs, *_ = env.step(actions)
    with pytest.raises(ValueError, match="num_segments"):
        agents.load(coordinator_checkpoint["checkpoint"], kind="hierarchical", num_segments=3)


PREVIOUS = str(SHIPPED / "ik_step_dqn.pt")  # the previous shipped hierarchy: DQN steps toward IK plans


@pytest.mark.parametrize("checkpoint", ["default", PREVIOUS])
@pytest.mark.parametrize("n", [4, 8, 16])
def test_shipped_hierarchy_loads_for_n(n, checkpoint):
    controller = agents.load(checkpoint, kind="hierarchical", num_segments=n)
    env = sae.parallel_env(num_segments=n, max_cycles=5)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(controller.act(obs))
    assert np.allclose(env.subgoals, controller.act(obs)[COORDINATOR], atol=1e-5)


@pytest.mark.parametrize("n, at_least", [(1, 0.85), (2, 0.8), (3, 0.85)])
def test_shipped_hierarchy_reaches_on_short_arms(n, at_least, capsys):
    """The default goal-setter was trained on 1, 2, 4 and 8 segments: it reaches on the shortest arms too (500
    episodes, seed 1000: 98.0 / 94.6 / 99.0%; the IK reference 86.4 / 96.6 / 100%; trained on 4 and 8 alone it got
    7.4 / 84.4 / 97.6%). 40 episodes on other seeds here."""
    assert main(["evaluate", "default", "--task", "reach", "--num-segments", str(n), "--episodes", "40", "--seed",
                 "321", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["num_segments"] == n and result["success_rate"] >= at_least


def test_every_size_gets_the_n_agnostic_coordinator():
    for n in (1, 7, 8):
        controller = agents.load(PREVIOUS, kind="hierarchical", num_segments=n)
        assert controller.coordinator.agnostic and controller.plan_frame == "base"
        env = sae.parallel_env(num_segments=n, max_cycles=3)
        obs, _ = env.reset(seed=0)
        env.step(controller.act(obs))
        controller = agents.load("default", kind="hierarchical", num_segments=n)
        assert controller.plan_frame == "base"
        env = sae.parallel_env(num_segments=n, max_cycles=3)
        obs, _ = env.reset(seed=0)
        env.step(controller.act(obs))
    with pytest.raises(ValueError, match="num_segments"):
        agents.load("default", kind="hierarchical", num_segments=0)


def test_evaluate_default_reach_json(capsys):
    assert main(["evaluate", "default", "--task", "reach", "--num-segments", "4", "--episodes", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"success_rate", "mean_final_error", "episodes", "num_segments"} <= set(result)
    assert result["episodes"] == 3 and result["num_segments"] == 4 and result["coordinator"] == "learned"


def test_a_hierarchy_over_another_local_policy(capsys):
    """``local=`` (``segarm evaluate --local``): the goal-setter's sub-goals, driven by another local policy (here
    the Beta actor of ``local_ppo_beta.pt``: its mean, inside [-1, 1])."""
    rl = str(SHIPPED / "local_ppo_beta.pt")
    own, other = agents.load("default", "hierarchical", 4), agents.load("default", "hierarchical", 4, local=rl)
    env = sae.parallel_env(num_segments=4)
    obs, _ = env.reset(seed=3)
    a, b, ref = own.act(obs), other.act(obs), agents.load(rl, "local", 4).act(obs)
    assert np.allclose(a[COORDINATOR], b[COORDINATOR])  # the same goal-setter
    assert all(np.allclose(b[k], ref[k]) for k in ref) and not all(np.allclose(a[k], ref[k]) for k in ref)
    assert main(["evaluate", "default", "--task", "reach", "--local", rl, "--episodes", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["local"] == rl
    assert main(["evaluate", "default", "--task", "hold", "--local", rl]) != 0
    assert "--local" in capsys.readouterr().err
    assert main(["evaluate", rl, "--task", "reach", "--local", rl]) != 0  # (a local checkpoint has no goal-setter)
    assert "is not one" in capsys.readouterr().err


def test_train_subgoals_with_no_training_pairs_the_goal_setter_with_another_local_policy(tmp_path, capsys):
    rl = str(SHIPPED / "local_ppo_beta.pt")
    assert main(["train", "goal-setter", "--start", "default", "--iterations", "0", "--local", rl, "--num-envs", "4",
                 "--log-dir", str(tmp_path)]) == 0
    out = tmp_path / "subgoals_continuous.pt"
    new, old = load_checkpoint(out, "hierarchical"), load_checkpoint("default", "hierarchical")
    assert new["info"]["local_from"] == rl and new["head"] == old["head"]
    assert all(torch.equal(new["state_dict"][k], v) for k, v in old["state_dict"].items())  # the same goal-setter
    ref = load_checkpoint(rl)["actor_state_dict"]
    assert all(torch.equal(new["local"]["actor_state_dict"][k], v) for k, v in ref.items())
    with pytest.raises(ValueError, match="not a learned goal-setter"):
        agents.policies.goal_setter.with_local(PREVIOUS_IK_DQN, rl, tmp_path / "x")


def test_ik_planner_steps_toward_the_solution():
    cfg = sae.make_config(num_segments=3)
    env = DecisionVecEnv(2, 3, lambda obs: torch.zeros(*obs.shape[:2], 6), seed=0)
    f = env.fields()
    planner = IKPlanner(cfg.arm, 0.2)
    q = f.q.reshape(2, -1).double().numpy()
    kin = planner.kin
    assert np.allclose(planner.plan(q[0], f.goal[0].double().numpy(), 0.0), kin.tip_positions(q[0]))
    full = planner.plan(q[0], f.goal[0].double().numpy(), math.inf)
    assert np.linalg.norm(full[-1] - f.goal[0].double().numpy()) < 1e-2
    plans = planner(env)
    assert plans.shape == (2, 3, 3) and torch.isfinite(plans).all()


def test_fabrik_keeps_spans_and_reaches_reachable_targets():
    lo, hi = span_range(sae.ArmSpec())
    assert (lo, hi) == pytest.approx((0.437, 0.937), abs=0.01)  # (a 1 m segment: 0.4374, 0.9371 measured)
    tips = torch.tensor([[[0.0, 0.0, 0.9], [0.0, 0.0, 1.8], [0.0, 0.0, 2.7]]])
    target = torch.tensor([[1.0, 0.5, 1.5]])
    plan = fabrik(tips, target, lo, hi, iters=20)
    pts = torch.cat([torch.zeros(1, 1, 3), plan], dim=1)
    spans = (pts[:, 1:] - pts[:, :-1]).norm(dim=-1)
    assert torch.all(spans >= lo - 1e-6) and torch.all(spans <= hi + 1e-6)
    assert (plan[0, -1] - target[0]).norm() < 1e-3
    assert torch.allclose(waypoint(tips[:, -1], target, 0.5)[0].sub(tips[0, -1]).norm(), torch.tensor(0.5))


def test_local_vec_env_under_a_coordinator():
    calls = []

    def hold(view):
        f = view.fields()
        calls.append(int(f.deciding.sum()))
        return f.tips.clone()

    env = LocalSegmentsVecEnv(4, num_segments=2, coordinator=hold, subgoal_period=3, max_cycles=10)
    assert env.cfg.subgoal_source == "coordinator"
    for _ in range(6):
        obs, rewards, dones, extras = env.step(torch.zeros(env.num_envs, 6))
    assert calls and calls[0] == 4 and torch.isfinite(rewards).all()


def test_extend_experiment_smoke(tmp_path):
    rows = extend.run(segments=(2, 3), env_steps=30, num_arms=8, out=tmp_path, progress=False, train_on=(2,),
                      rounds=1)
    assert {r["coordinator"] for r in rows} == {"learned", "learned-rl", "ik-oracle", "ik-oracle-step-0.3",
                                                "geometric-fabrik"}
    learned = {r["checkpoint"] for r in rows if r["coordinator"] == "learned"}
    assert len(learned) == 1, "one goal-setter, trained on 2 segments, evaluated on every N"
    for name in ("extend.csv", "extend.png", "extend.md"):
        assert (tmp_path / name).stat().st_size > 0
    assert "| 3 | learned |" in (tmp_path / "extend.md").read_text()


def test_shipped_files_exist():
    assert (SHIPPED / "goal_setter_dagger.pt").is_file() and (SHIPPED / "local_clone.pt").is_file()
    assert load_checkpoint("default", "hierarchical")["kind"] == "goal-setter"  # the learned goal-setter ships


def test_evaluate_scripted_reference_json(capsys):
    assert main(["evaluate", "scripted", "--task", "reach", "--num-segments", "2", "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["coordinator"] == "ik-oracle" and result["episodes"] == 2


def test_controllers_reject_bad_observations(tmp_path):
    controller = agents.load("default", kind="hierarchical", num_segments=4)
    obs, _ = sae.parallel_env(num_segments=4).reset(seed=0)
    with pytest.raises(ValueError, match="segment_3"):
        controller.act({k: v for k, v in obs.items() if k != "segment_3"})
    with pytest.raises(ValueError, match="coordinator_0"):
        controller.act({k: v for k, v in obs.items() if k != COORDINATOR})
    with pytest.raises(ValueError, match="finite"):
        controller.act({**obs, "segment_1": np.full_like(obs["segment_1"], np.nan)})
    with pytest.raises(ValueError, match="shape"):
        controller.act({**obs, COORDINATOR: obs[COORDINATOR][:-1]})
    with pytest.raises(ValueError, match="coordinator_0.*finite"):
        controller.act({**obs, COORDINATOR: np.full_like(obs[COORDINATOR], np.nan)})
    with pytest.raises(ValueError, match=r"segment_4.*num_segments=5"):
        controller.act({**obs, "segment_4": obs["segment_3"]})
    with pytest.raises(ValueError, match="not agents"):
        controller.act({**obs, "segment_x": obs["segment_3"]})
    with pytest.raises(TypeError, match="dict"):
        controller.act(list(obs.values()))
    foreign = tmp_path / "foreign.pt"
    torch.save({"kind": "local"}, foreign)
    with pytest.raises(ValueError, match="not a segarm coordinator checkpoint"):
        agents.load(str(foreign), kind="hierarchical", num_segments=4)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="broken.pt"):
        agents.load(str(broken), kind="hierarchical", num_segments=4)


def test_n_agnostic_coordinator_runs_on_any_n(tmp_path):
    result = train(3, "default", seed=0, config=TINY, log_dir=str(tmp_path), progress=False, agnostic=True)
    for n in (2, 5):
        controller = agents.load(result["checkpoint"], kind="hierarchical", num_segments=n)
        env = sae.parallel_env(num_segments=n, max_cycles=4)
        obs, _ = env.reset(seed=1)
        while env.agents:
            obs, *_ = env.step(controller.act(obs))


def test_with_subgoals_rebuilds_the_env_observation():
    """The controller's relabelling equals what a subgoal_frame="base" env shows for the same sub-goals."""
    from agents.policies.hierarchical import with_subgoals

    n = 3
    world = sae.parallel_env(num_segments=n, neighbor_depth=2)
    base = sae.parallel_env(num_segments=n, neighbor_depth=2, subgoal_frame="base")
    obs_w, _ = world.reset(seed=1)
    base.reset(seed=1)
    target = np.random.default_rng(0).uniform(-0.5, 0.5, (n, 3)).astype(np.float32)
    zero = {a: np.zeros(6, np.float32) for a in base.segment_agents}
    obs_b, *_ = base.step({COORDINATOR: target, **zero})
    obs_w, *_ = world.step({COORDINATOR: world.tip_positions.astype(np.float32), **zero})
    stack = np.stack([obs_w[a] for a in world.segment_agents])
    np.testing.assert_allclose(with_subgoals(stack, target), np.stack([obs_b[a] for a in base.segment_agents]),
                               atol=1e-6)


@pytest.mark.parametrize("trained, frame", [("base", "world"), ("base", "base"), ("world", "base")])
def test_coordinator_drives_either_env(tmp_path, trained, frame):
    """A coordinator trained with base-frame sub-goals plays a world-frame env (relabelling its segments'
    observations itself) and a base-frame env (through the env's own sub-goals); a base-frame env gets base-frame
    targets from a coordinator trained with world-frame ones too."""
    ckpt = train(2, "default", seed=0, config=TINY, log_dir=str(tmp_path), progress=False, subgoal_frame=trained)
    assert load_checkpoint(ckpt["checkpoint"], "coordinator")["env_cfg"]["subgoal_frame"] == trained
    controller = agents.load(ckpt["checkpoint"], kind="hierarchical", num_segments=2, subgoal_frame=frame)
    env = sae.parallel_env(num_segments=2, max_cycles=25, subgoal_frame=frame)
    obs, _ = env.reset(seed=4)
    controller.reset()
    while env.agents:
        actions = controller.act(obs)
        assert env.action_space(COORDINATOR).contains(actions[COORDINATOR])
        obs, *_ = env.step(actions)
    if frame == "base":  # the env holds the plan's base-frame targets the controller sent
        np.testing.assert_allclose(env._engine.subgoal_local[0], controller._action, atol=1e-6)
    with pytest.raises(ValueError, match="subgoal_frame"):
        agents.load(ckpt["checkpoint"], kind="hierarchical", num_segments=2, subgoal_frame="tip")


def test_coordinator_of_another_action_table_is_refused(coordinator_checkpoint, tmp_path):
    data = read(coordinator_checkpoint["checkpoint"])
    data["steps_table"] = [0.0, *STEPS]  # e.g. a checkpoint from before the "hold" plan was removed
    path = tmp_path / "old.pt"
    torch.save(data, path)
    with pytest.raises(ValueError, match="retrain"):
        IKStepDQN(path, 2)


def test_ship_a_per_n_coordinator_keeps_the_n_agnostic_default(tmp_path, monkeypatch, capsys):
    """--ship of a coordinator trained for one N installs shipped_hierarchical_n{N}.pt, the default for that N alone;
    an N-agnostic one becomes the default for every other N; the models they replace as defaults keep their files
    and names, and the manifest records both new ones with their checksums (in a scratch copy of the shipped
    folder)."""
    import shutil

    from agents import registry

    shipped = tmp_path / "shipped"
    shutil.copytree(SHIPPED, shipped)
    before = (shipped / "goal_setter_dagger.pt").read_bytes()
    monkeypatch.setattr(registry, "SHIPPED", shipped)
    assert main(["train", "ik-step-finetune", "--num-segments", "2", "--num-envs", "8", "--env-steps", "40",
                 "--demonstrations", "1", "--log-dir", str(tmp_path / "h"), "--threads", "1", "--ship"]) == 0
    out = capsys.readouterr().out
    result = json.loads(out[out.index("{\n") :])
    assert result["shipped"] == str(shipped / "shipped_hierarchical_n2.pt")
    assert not agents.load("default", kind="hierarchical", num_segments=2).coordinator.agnostic  # the new one
    for n in (1, 3, 4):  # every other N: the goal-setter for any N, untouched
        assert isinstance(agents.load("default", kind="hierarchical", num_segments=n).coordinator,
                          LearnedGoalSetter)
    assert main(["train", "coordinator", "--agnostic", "--num-segments", "2", "--num-envs", "8", "--env-steps", "40",
                 "--log-dir", str(tmp_path / "c"), "--threads", "1", "--ship"]) == 0
    assert (shipped / "goal_setter_dagger.pt").read_bytes() == before
    assert agents.load("default", kind="hierarchical", num_segments=3).coordinator.agnostic
    assert isinstance(agents.load("goal-setter-dagger", kind="hierarchical", num_segments=3).coordinator,
                      LearnedGoalSetter)  # (the former default, by its name)
    records = {r["name"]: r for r in registry.records()}
    assert records["shipped-hierarchical"]["default"] and not records["goal-setter-dagger"]["default"]
    for name in ("shipped-hierarchical", "shipped-hierarchical-n2"):
        assert records[name]["sha256"] == registry.sha256(shipped / records[name]["file"])
        assert f"| `{name}` (default) | hierarchical |" in registry.table()  # (segarm models lists them)


def test_coordinator_fields_name_the_env_observation():
    from agents.policies.fields import coordinator_fields

    env = sae.parallel_env(num_segments=3)
    obs, _ = env.reset(seed=2)
    f, coord = coordinator_fields(3), obs[COORDINATOR]
    assert coord.shape == (max(s.stop for s in f.values()),)
    np.testing.assert_allclose(coord[f["tips"]], env.tip_positions.reshape(-1), atol=1e-6)
    np.testing.assert_allclose(coord[f["end_effector"]], env.tip_positions[-1], atol=1e-6)
    np.testing.assert_allclose(coord[f["goal"]], env.goal, atol=1e-6)
    np.testing.assert_allclose(coord[f["subgoals"]], env.subgoals.reshape(-1), atol=1e-6)
    assert coord[f["acting"]][0] == 1.0  # the coordinator acts at reset


def test_the_dqn_coordinator_trains_through_a_vecenv_view():
    from rsl_rl.env import VecEnv

    from agents.train.ik_step_dqn import PlanVecEnv

    env = PlanVecEnv(6, num_segments=2, seed=0)
    assert isinstance(env, VecEnv) and env.num_actions == len(STEPS)
    obs = env.get_observations()["policy"]
    assert obs.shape == (6, 9) and bool(env.deciding.all())
    obs, reward, dones, extras = env.step(torch.zeros(6, dtype=torch.long))
    assert bool(extras["decided"].all()) and reward.shape == dones.shape == (6,)
    assert extras["final_observation"].shape == obs["policy"].shape and {"time_outs", "log"} <= set(extras)
