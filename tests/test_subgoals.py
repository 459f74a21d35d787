"""The learned goal-setter: its features, its networks on any N, its training loops, and a shipped hierarchy that
runs no IK solver, Jacobian or planner while it acts."""

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.algorithms.ppo import distribution_of
from agents.checkpoints import SHIPPED, load_checkpoint, read
from agents.cli import main
from agents.policies import goal_setter as sg
from agents.train import goal_setter_apg, goal_setter_ppo, goal_setter_rl
from agents.train import goal_setter_dagger as train
from segmented_arm_env.engine import oracle
from segmented_arm_env.views.multiagent import COORDINATOR

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A goal-setter imitated for one short round, then each head fine-tuned by RL for a few steps."""
    out = tmp_path_factory.mktemp("subgoals")
    cfg = train.ImitationConfig(rounds=2, steps=8, num_arms=8, updates=5, sizes=(3,), teacher_rounds=1,
                                final_learning_rate=1e-4, clearance_weight=1.0)
    first = train.imitate(config=cfg, log_dir=str(out), progress=False)
    rl = goal_setter_rl.RLConfig(env_steps=40, num_arms=8, sizes=(3,), warmup=10, batch=16, log_every=20)
    paths = {head: goal_setter_rl.reinforce(first["checkpoint"], config=rl, log_dir=str(out), progress=False, head=head)
             for head in ("continuous", "dqn")}
    return {"imitation": first, **paths}


def test_training_loops_write_loadable_checkpoints(tiny):
    history = tiny["imitation"]["history"]
    assert len(history) == 2
    assert [row["learning_rate"] for row in history] == pytest.approx([1e-3, 1e-4])  # the cosine decay's two ends
    for head in ("continuous", "dqn"):
        data = load_checkpoint(tiny[head]["checkpoint"], "hierarchical")
        assert data["kind"] == "goal-setter" and data["head"] == head
        assert "RL" in data["info"]["trained_by"]
        assert tiny[head]["history"] and tiny[head]["history"][-1]["updates"] > 0


def test_clearance_loss_penalises_sub_goals_nearer_the_sphere_than_the_teachers():
    """DAgger's optional clearance term: zero for the teacher's own sub-goals and for moving away from the sphere,
    ((d / MAX_STEP) ** 2) per segment for moving d toward it from where the teacher keeps the tip."""
    env = train.GoalSetterEnv(4, 3, None, 1, **train.TASKS["obstacles"])
    x, label = env.features(), torch.zeros(4, 3, 3)
    centre = x[..., sg.SLOTS_AT : sg.SLOTS_AT + 3]  # (the nearest sphere's centre from every tip)
    toward = 0.1 * centre / centre.norm(dim=-1, keepdim=True)
    assert torch.allclose(train._closer(x, toward, label), torch.full((4,), 3 * (0.1 / sg.MAX_STEP) ** 2))
    assert float(train._closer(x, -toward, label).abs().max()) == 0.0
    assert float(train._closer(x, label, label).abs().max()) == 0.0
    gap = centre.norm(dim=-1) - x[..., sg.SLOTS_AT + 6]  # each tip's gap to the sphere; counted from 0.05 m nearer:
    within = train._closer(x[:1, :1], toward[:1, :1], label[:1, :1], within=float(gap[0, 0]) - 0.05)
    assert float(within) == pytest.approx((0.05 / sg.MAX_STEP) ** 2, rel=1e-4)
    free = train.GoalSetterEnv(2, 3, None, 1)  # no obstacle slots filled: nothing to keep clear of
    assert float(train._closer(free.features(), toward[:2], label[:2]).abs().max()) == 0.0
    # the DQN's clearance margin: each branch's bins, the other axes at the teacher's (here 0)
    bins = train._closer_bins(x, label)
    assert bins.shape == (4, 3, 3, len(sg.BINS))
    one = torch.zeros(4, 3, 3, 3, len(sg.BINS))  # every branch's bins as a whole displacement, like _closer's
    for k in range(3):
        one[:, :, k, k] = sg.BIN_VALUES
    want = torch.stack([torch.stack([train._closer(x, one[..., a].select(2, k), label) for a in range(len(sg.BINS))],
                                    -1) for k in range(3)], 1)  # (4, 3 axes, K): summed over segments, squared
    assert torch.allclose((bins**2).sum(1), want, atol=1e-6)
    assert float(bins[..., sg.BINS.index(0.0)].abs().max()) == 0.0


def test_dqn_imitation_warm_starts_from_a_continuous_goal_setter(tiny):
    """``imitate(head="dqn", start=continuous)``: a branching network whose encoder and hidden head layers start as
    the continuous one's; its checkpoint names the start."""
    start = tiny["imitation"]["checkpoint"]
    source = sg.load_net(load_checkpoint(start, "hierarchical"), start)
    cfg = train.ImitationConfig(rounds=1, steps=4, num_arms=4, updates=1, learning_rate=0.0, sizes=(3,),
                                teacher_rounds=0)
    out = train.imitate(config=cfg, log_dir=None, progress=False, head="dqn", start=start)
    net = out["net"]
    assert isinstance(net, sg.BranchQNet)
    for a, b in ((net.encode, source.encode), (net.head[:-1], source.head[:-1])):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))
    assert load_checkpoint(tiny["dqn"]["checkpoint"], "hierarchical")["info"]["start"] == start
    first = load_checkpoint(start, "hierarchical")["info"]
    assert first["start"] is None and first["wall_time_s"] > 0


def test_dqn_margin_grows_with_the_bins_distance():
    """DQfD's margin loss over ordered bins: zero once the expert's bin leads every other by its margin; a Q-head
    preferring a bin far from the expert's pays more than one preferring its neighbour."""
    k, expert = len(sg.BINS), torch.full((1, 1, 1), float(sg.BINS.index(0.0)))
    lead = torch.zeros(1, 1, 1, k)
    lead[..., int(expert)] = train.MARGIN + 2 * train.MARGIN_SLOPE
    assert float(train._margin_loss(lead, expert, train.MARGIN)) == 0.0
    near, far = torch.zeros(1, 1, 1, k), torch.zeros(1, 1, 1, k)
    near[..., int(expert) + 1] = far[..., k - 1] = 5.0  # (more than any margin: that bin sets the max)
    cost_near, cost_far = (float(train._margin_loss(q, expert, train.MARGIN)) for q in (near, far))
    assert cost_far - cost_near == pytest.approx(train.MARGIN_SLOPE * (sg.BINS[-1] - sg.BINS[int(expert) + 1])
                                                 / sg.MAX_STEP, rel=1e-5)


@pytest.mark.parametrize("bad", [{"clearance_weight": -1.0}, {"clearance_weight": float("nan")},
                                 {"clearance_within": 0.0}])
def test_imitation_settings_are_validated(bad):
    with pytest.raises(ValueError, match="clearance"):
        train.imitate(config=train.ImitationConfig(rounds=1, **bad), log_dir=None, progress=False)


@pytest.mark.parametrize("n", [1, 3, 7])
def test_one_network_for_every_n(tiny, n):
    """Shared per-segment heads and pooling: the same weights run on any N, with bounded displacements."""
    for head in ("continuous", "dqn"):
        net = sg.load_net(load_checkpoint(tiny[head]["checkpoint"], "hierarchical"), "tiny")
        x = torch.randn(5, n, sg.FEATURES)
        d = sg.displacement(net, x)
        assert d.shape == (5, n, 3) and bool((d.abs() <= sg.MAX_STEP + 1e-6).all())


def test_features_agree_between_the_engine_and_the_observations():
    """The PettingZoo controller computes the features from its observations (forward kinematics of the observed
    angles); the batched trainer from the engine's state: the same numbers."""
    env = sae.parallel_env(num_segments=4, num_obstacles=1)
    obs, _ = env.reset(seed=3)
    e = env._engine  # (the test reads the engine behind the env, to compare)
    t = {k: torch.as_tensor(np.asarray(v)) for k, v in
         {"q": e.q, "tips": e.tips, "bases": e.bases, "goal": e.goal, "s": e.spheres, "p": e.sphere_present}.items()}
    want = sg.features(t["q"], t["tips"], t["bases"], t["goal"], t["s"], t["p"])
    coordinator = sg.LearnedGoalSetter(sg.GoalSetterNet(), 4)
    captured = {}
    original = sg.features

    def spy(*args):
        captured["x"] = original(*args)
        return captured["x"]

    sg.features = spy
    try:
        segments = np.stack([obs[f"segment_{i}"] for i in range(4)])
        coordinator.plan(segments, obs[COORDINATOR])
    finally:
        sg.features = original
    np.testing.assert_allclose(captured["x"].numpy(), want.numpy(), atol=1e-5)
    assert float(want[..., -sg.SLOT * sg.OBSTACLE_SLOTS:].abs().sum()) > 0  # (it sees the obstacle)


SHIPPED_DQN = str(Path(agents.__file__).parent / "shipped" / "goal_setter_dqn_dagger.pt")
SHIPPED_APG16 = str(Path(agents.__file__).parent / "shipped" / "goal_setter_apg16.pt")
SHIPPED_APG8 = str(Path(agents.__file__).parent / "shipped" / "goal_setter_apg8.pt")
SHIPPED_REWARD_DQN = str(Path(agents.__file__).parent / "shipped" / "reward_only_dqn.pt")
SHIPPED_REWARD_APG = str(Path(agents.__file__).parent / "shipped" / "reward_only_apg.pt")
SHIPPED_REWARD_SPHERES = str(Path(agents.__file__).parent / "shipped" / "reward_only_apg_spheres.pt")
SHIPPED_DAGGER_SPHERES = str(Path(agents.__file__).parent / "shipped" / "goal_setter_dagger_spheres.pt")


@pytest.mark.parametrize("source, n, cfg", [("default", 4, {}), ("default", 5, {"num_obstacles": 1}),
                                            ("default", 4, {"joint_failures": 2}),
                                            (SHIPPED_DQN, 6, {"num_obstacles": 1}),
                                            (SHIPPED_APG16, 5, {"num_obstacles": 1}),
                                            (SHIPPED_APG8, 16, {"num_obstacles": 1}),
                                            (SHIPPED_REWARD_DQN, 5, {}), (SHIPPED_REWARD_APG, 12, {}),
                                            (SHIPPED_REWARD_SPHERES, 6, {"num_obstacles": 1}),
                                            (SHIPPED_DAGGER_SPHERES, 7, {"num_obstacles": 3})])
def test_shipped_hierarchy_acts_with_no_ik(forbid_planners, source, n, cfg):
    """The shipped goal-setters (the default continuous one, the paper's DQN, the two RL taught by analytic
    gradients) set every sub-goal with their networks alone."""
    controller = agents.load(source, kind="hierarchical", num_segments=n)
    assert isinstance(controller.coordinator, sg.LearnedGoalSetter)
    assert isinstance(controller.coordinator.net, sg.BranchQNet) == (source in (SHIPPED_DQN, SHIPPED_REWARD_DQN))
    env = sae.parallel_env(num_segments=n, **cfg)
    obs, _ = env.reset(seed=11)
    controller.reset()
    forbid_planners()
    plans = 0
    for _ in range(30):
        actions = controller.act(obs)
        plans += bool(obs[COORDINATOR][controller.acting][0] > 0.5)
        assert set(actions) == set(env.agents)
        obs, _, term, trunc, _ = env.step(actions)
        if any(term.values()) or any(trunc.values()):
            break
    assert plans >= 1


def test_joint_phase_two_smoke(tiny, tmp_path):
    """Phase 2: PPO of the local policy under the goal-setter, then RL of the goal-setter over it."""
    rl = goal_setter_rl.RLConfig(env_steps=5, num_arms=4, sizes=(2,), warmup=1, batch=4)
    out = goal_setter_rl.joint(tiny["continuous"]["checkpoint"], rounds=1, ppo_iterations=1, rl=rl, num_envs=4,
                           num_segments=2, log_dir=str(tmp_path), mix=({},), progress=False)
    data = load_checkpoint(out["checkpoint"], "hierarchical")
    assert data["info"]["local_source"] == out["local"] and out["local"].endswith(".pt")
    controller = agents.load(out["checkpoint"], kind="hierarchical", num_segments=3)
    obs, _ = sae.parallel_env(num_segments=3).reset(seed=0)
    assert set(controller.act(obs)) == {COORDINATOR, "segment_0", "segment_1", "segment_2"}


def test_joint_phase_two_goes_on_with_the_local_policys_distribution(tiny, tmp_path):
    """Phase 2 over a Beta local policy (the PPO-alone one) fine-tunes that Beta actor; an unknown one is refused."""
    beta = str(SHIPPED / "local_ppo_beta.pt")
    rl = goal_setter_rl.RLConfig(env_steps=2, num_arms=4, sizes=(2,), warmup=10**9)
    out = goal_setter_rl.joint(tiny["continuous"]["checkpoint"], beta, rounds=1, ppo_iterations=1, rl=rl, num_envs=4,
                           num_segments=2, log_dir=str(tmp_path), mix=({},), progress=False, critic_warmup=0)
    infos = load_checkpoint(out["local"])["infos"]
    assert distribution_of(infos) == "beta" and infos["resumed_from"] == beta
    with pytest.raises(ValueError, match="distribution_cfg.class_name"):
        distribution_of({"actor_cfg": {"distribution_cfg": {"class_name": "CauchyDistribution"}}})


def test_ppo_refines_the_continuous_goal_setter(tiny, tmp_path):
    """PPO of the goal-setter: the critic alone first (the network as it started), then clipped updates anchored to
    the start; arm-steps count on, the checkpoint says RL; a DQN start or an empty budget is refused."""
    start = tiny["imitation"]["checkpoint"]
    cfg = goal_setter_ppo.PPOConfig(env_steps=30, steps=10, num_arms=4, sizes=(2,), critic_iterations=2, mini_batch=16)
    out = goal_setter_ppo.train(start, config=cfg, log_dir=str(tmp_path), progress=False, mix=({},), save_every=10)
    first = sg.load_net(read(start), start)
    trained = load_checkpoint(out["checkpoint"], "hierarchical")
    assert "RL (PPO" in trained["info"]["trained_by"] and len(out["history"]) == 3
    assert [r["arm_steps"] for r in out["history"]] == [tiny["imitation"]["history"][-1]["arm_steps"] + 40 * k
                                                        for k in (1, 2, 3)]
    assert out["history"][0]["kl"] == 0.0 and out["history"][-1]["kl"] > 0.0  # (the policy moves from rollout 3)
    x = train.GoalSetterEnv(2, 2, None, 0).features()
    with torch.no_grad():
        assert 0.0 < float((out["net"](x) - first(x)).abs().max()) < 0.5
    assert len(list(tmp_path.glob("subgoals_at_*.pt"))) == 3
    assert main(["train", "subgoals", "--algo", "ppo", "--iterations", "0", "--start", start, "--env-steps", "100",
                 "--num-envs", "2", "--sizes", "2", "--mix", "free", "--log-dir", str(tmp_path / "cli"),
                 "--threads", "1"]) == 0
    assert "RL (PPO" in load_checkpoint(tmp_path / "cli" / "subgoals_ppo.pt", "hierarchical")["info"]["trained_by"]
    with pytest.raises(ValueError, match="continuous"):
        goal_setter_ppo.train(tiny["dqn"]["checkpoint"], config=cfg, log_dir=None, progress=False, mix=({},))
    with pytest.raises(ValueError, match="env_steps"):
        goal_setter_ppo.train(start, config=goal_setter_ppo.PPOConfig(env_steps=5, steps=10), log_dir=None,
                              progress=False)


def test_subgoals_cli_smoke(tmp_path, capsys):
    code = main(["train", "goal-setter", "--iterations", "1", "--env-steps", "5", "--num-envs", "4", "--sizes", "2",
                 "--mix", "free", "--num-segments", "2", "--log-dir", str(tmp_path), "--threads", "1",
                 "--teacher-influence", "0.5", "--save-every", "2", "--blind-teacher"])
    assert code == 0
    assert '"success_rate"' in capsys.readouterr().out
    assert (tmp_path / "subgoals_continuous.pt").is_file()
    # snapshots: the last DAgger round's (240 arm-steps), then RL's every 2 env steps and its last
    assert sorted(p.name for p in tmp_path.glob("subgoals_at_*.pt")) == [f"subgoals_at_{k}.pt" for k in (240, 248, 256,
                                                                                                         260)]
    info = read(tmp_path / "subgoals_imitation_continuous.pt")["info"]
    assert info["config"]["teacher_influence"] == 0.5 and info["config"]["blind_teacher"]
    assert info["trained_by"] == "imitation (DAgger of the blind IK teacher)"


def test_blind_teacher_plans_as_if_there_were_no_obstacles():
    """``blind_teacher``: the DAgger labels are the teacher's plans without the spheres (plain DLS steps), while the
    student's features still hold them; the sighted teacher detours on the same states."""
    policy = agents.load("default", kind="local", num_segments=3).policy
    kw = {"num_obstacles": 1, "obstacle_placement": "path", "obstacle_radius": (0.25, 0.3)}
    blind = train.GoalSetterEnv(16, 3, policy, seed=5, blind_teacher=True, **kw)
    sighted = train.GoalSetterEnv(16, 3, policy, seed=5, **kw)
    ids = torch.arange(16)
    f = blind.view.fields()
    assert bool((f.present[:, 0] > 0.5).all()) and torch.equal(blind.features(ids), sighted.features(ids))
    q, goal = f.q.reshape(16, -1).double().numpy(), f.goal.double().numpy()
    free = np.stack([oracle.targets(blind.teacher.kin, blind.teacher.plan_angles(q[k], goal[k], spheres=None))[1]
                     for k in range(16)])
    expected = (torch.as_tensor(free, dtype=f.tip_local.dtype) - f.tip_local).clamp(-sg.MAX_STEP, sg.MAX_STEP)
    torch.testing.assert_close(blind.teach(ids), expected)
    assert not torch.allclose(sighted.teach(ids), expected)


def test_bad_goal_setter_checkpoints(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read"):
        agents.load(str(bad), kind="hierarchical")
    torch.save({"kind": "subgoals", "state_dict": {}, "local": {}, "head": "continuous", "features": 3,
                "bins": list(sg.BINS), "max_step": sg.MAX_STEP, "hidden": 8}, bad)
    with pytest.raises(ValueError, match="another version"):
        agents.load(str(bad), kind="hierarchical")
    old_bins = {"kind": "subgoals", "state_dict": {}, "local": {}, "head": "dqn", "features": sg.FEATURES,
                "bins": [-0.25, -0.08, -0.025, 0.0, 0.025, 0.08, 0.25], "max_step": sg.MAX_STEP, "hidden": 8}
    torch.save(old_bins, bad)  # (the earlier DQN bins)
    with pytest.raises(ValueError, match="another version"):
        agents.load(str(bad), kind="hierarchical")
    with pytest.raises(ValueError, match="head"):
        sg.build("ppo")


def test_a_copy_of_the_batched_env_replays_the_same_episode():
    """benchmarks/studies/goal_setter_search.py's premise: a deep copy of the env goes on exactly as the env does."""
    policy = agents.checkpoints.actor(agents.checkpoints.local_part("default"))[0]
    env = train.GoalSetterEnv(6, 2, policy, seed=3, **train.TASKS["obstacles"])
    disp = torch.full((6, 2, 3), 0.05)
    env.step(disp)
    twin = copy.deepcopy(env, memo={id(policy): policy})
    for _ in range(15):
        a, b = env.step(disp)[0], twin.step(disp)[0]
        assert torch.equal(a.coordinator_reward, b.coordinator_reward) and torch.equal(a.collision, b.collision)
    assert torch.equal(env.view.fields().q, twin.view.fields().q)


@pytest.mark.parametrize("method", ["best-of-k", "rollout"])
def test_goal_setter_search_benchmark_smoke(tmp_path, method):
    out = subprocess.run([sys.executable, "benchmarks/studies/goal_setter_search.py", "--method", method, "--start",
                          str(SHIPPED / "goal_setter_dagger.pt"), "--sizes", "2", "--arms", "16", "--copies",
                          "2", "--iterations", "1", "--updates", "2", "--horizon", "3", "--every", "1",
                          "--check-every", "99", "--out", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, check=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    row = json.loads(out.stdout.splitlines()[-1])
    # iteration 0 plays the shipped start (0.69-1.0 of 16 arms over 6 episode seeds) before two regression steps (loss
    # 0.04-0.08 measured)
    assert row["iteration"] == 0 and row["greedy_2_1"] >= 0.5 and 0.0 < row["loss"] < 0.5, row
    if method == "best-of-k":  # copy 0 is the greedy episode: the best copy succeeds wherever it does (0.81 measured)
        assert row["best_2_1"] >= row["greedy_2_1"]
    else:
        assert "changed_2_1" in row
    data = read(tmp_path / f"subgoals_{method}.pt")
    assert sg.load_net(data, "search")(torch.zeros(1, 2, sg.FEATURES)).shape == (1, 2, 3)


def test_outcome_of_an_episode_ended_by_a_collision_survives_the_reset():
    """The step's collision flags and clearances are those of the step, not of the new episode's pose."""
    policy = agents.checkpoints.actor(agents.checkpoints.local_part("default"))[0]
    env = train.GoalSetterEnv(16, 3, policy, seed=4, **{**train.TASKS["obstacles"], "terminate_on_collision": True})
    crashes = 0
    for _ in range(60):
        f = env.view.fields()  # (every tip pulled toward the first sphere's centre)
        out, done = env.step((f.obstacles[:, 0, None, :3] - f.tips).clamp(-sg.MAX_STEP, sg.MAX_STEP))
        crashed = done & out.terminated & ~out.success
        assert bool(out.collision[crashed].all()) and bool((out.min_clearance[crashed] < 0).all())
        crashes += int(crashed.sum())
    assert crashes > 0


@pytest.mark.parametrize("n, task", [(2, {}), (4, train.TASKS["obstacles"]), (3, train.TASKS["failures"]),
                                     (4, {"joint_failures": 3, "failure_step": 12}), (3, train.TASKS["obstacles3"])])
def test_apg_rollout_replays_the_engine(n, task):
    """The analytic-gradient rollout is the engine's step with autograd: the same joint angles, step by step, in
    every arm until its episode ends (the engine then resets it), stuck joints (at reset or mid-episode) included;
    its cost has a gradient in the goal-setter."""
    policy = agents.checkpoints.actor(agents.checkpoints.local_part("default"))[0]
    net = sg.load_net(read(SHIPPED / "goal_setter_dagger.pt"), "shipped")
    env = train.GoalSetterEnv(6, n, policy, seed=11, **task)
    model = goal_setter_apg.rollout(copy.deepcopy(env, memo={id(policy): policy}), net, 40, goal_setter_apg.APGConfig())
    ended = torch.zeros(6, dtype=torch.bool)
    for t in range(40):
        ids = torch.nonzero(env.deciding)[:, 0]
        _, done = env.step(train._act(net, env, ids, env.features(ids) if len(ids) else None))
        live = ~(ended | done)
        torch.testing.assert_close(env.view.fields().q.reshape(6, -1)[live], model["angles"][t][live], atol=2e-5,
                                   rtol=0)
        ended |= done
    assert ended.any() and not ended.all()
    net.zero_grad()
    model["cost"].mean().backward()
    assert all(p.grad is not None for p in net.parameters()) and float(net.head[-1].weight.grad.abs().sum()) > 0.0


def test_apg_trains_the_continuous_goal_setter(tiny, tmp_path):
    start = tiny["imitation"]["checkpoint"]
    cfg = goal_setter_apg.APGConfig(iterations=2, horizon=12, num_arms=4, sizes=(2,))
    out = goal_setter_apg.train(start, config=cfg, log_dir=str(tmp_path), progress=False, save_every=1)
    first = sg.load_net(read(start), start)
    data = load_checkpoint(out["checkpoint"], "hierarchical")
    assert "analytic policy gradients" in data["info"]["trained_by"] and len(out["history"]) == 2
    row = out["history"][-1]
    assert row["arm_steps"] == tiny["imitation"]["history"][-1]["arm_steps"] + 2 * 12 * 16 and row["grad_norm"] > 0
    assert 0.0 < row["distance_to_goal"] < 3.0  # (the rollouts' last distances, Fig. 6's moving reward)
    assert {"success_2_0", "success_2_1", "collision_2_1", "success_2_3"} <= set(row)  # (the default mix: 4 envs)
    x = train.GoalSetterEnv(2, 2, None, 0).features()
    with torch.no_grad():
        assert 0.0 < float((out["net"](x) - first(x)).abs().max()) < 0.5
    assert len(list(tmp_path.glob("subgoals_at_*.pt"))) == 2
    assert main(["train", "subgoals", "--algo", "apg", "--iterations", "0", "--start", start, "--env-steps", "20",
                 "--num-envs", "2", "--sizes", "2", "--mix", "free", "obstacles2", "--log-dir", str(tmp_path / "cli"),
                 "--threads", "1", "--barrier-weight", "2.5", "--horizon", "10"]) == 0
    info = load_checkpoint(tmp_path / "cli" / "subgoals_apg.pt", "hierarchical")["info"]
    assert "analytic" in info["trained_by"] and info["config"]["clearance_weight"] == 2.5
    assert [m.get("num_obstacles", 0) for m in info["mix"]] == [0, 2]  # (obstacles2: two spheres on the path)
    assert info["config"]["horizon"] == 10 and info["config"]["iterations"] == 2  # (--env-steps 20 / --horizon 10)
    with pytest.raises(ValueError, match="continuous"):
        goal_setter_apg.train(tiny["dqn"]["checkpoint"], config=cfg, log_dir=None, progress=False)
    with pytest.raises(ValueError, match="horizon"):
        goal_setter_apg.train(start, config=goal_setter_apg.APGConfig(horizon=0), log_dir=None, progress=False)


def test_shipped_dagger_spheres_keeps_clear_of_two_spheres(capsys):
    """The default: goal-setter-dagger's recipe on one to three spheres (and 16 segments). Past two observed spheres at
    N = 8 it reached 92.5% of 200 episodes (seed 5000) and 19 of these 20, where goal-setter-dagger (one sphere in
    training) reached 25.5% and 5 of 20."""
    data = load_checkpoint("goal-setter-dagger-spheres", "hierarchical")
    assert [m.get("num_obstacles", 0) for m in data["info"]["mix"]] == [0, 1, 2, 3, 0]
    assert data["info"]["sizes"] == [1, 2, 4, 8, 16]
    assert load_checkpoint("default", "hierarchical")["info"] == data["info"]  # (the default hierarchy)
    assert main(["evaluate", "goal-setter-dagger-spheres", "--task", "obstacles", "--num-obstacles", "2",
                 "--num-segments", "8", "--episodes", "20", "--seed", "4242", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["observes_obstacles"] and result["num_obstacles"] == 2 and result["success_rate"] >= 0.75, result
