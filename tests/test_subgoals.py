"""The learned goal-setter: its features, its networks on any N, its training loops, and a shipped hierarchy that
runs no IK solver, Jacobian or planner while it acts."""

import numpy as np
import pinocchio as pin
import pytest
import torch

import agents
import segmented_arm_env as sae
from agents.checkpoints import load_checkpoint
from agents.cli import main
from agents.experts import avoid, fabrik, ik
from agents.policies import subgoals as sg
from agents.train import subgoals as train
from segmented_arm_env import kinematics, oracle
from segmented_arm_env.multiagent import COORDINATOR


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A goal-setter imitated for one short round, then each head fine-tuned by RL for a few steps."""
    out = tmp_path_factory.mktemp("subgoals")
    cfg = train.ImitationConfig(rounds=2, steps=8, num_arms=8, updates=5, sizes=(3,), teacher_rounds=1,
                                final_learning_rate=1e-4, clearance_weight=1.0)
    first = train.imitate(config=cfg, log_dir=str(out), progress=False)
    rl = train.RLConfig(env_steps=40, num_arms=8, sizes=(3,), warmup=10, batch=16, log_every=20)
    paths = {head: train.reinforce(first["checkpoint"], config=rl, log_dir=str(out), progress=False, head=head)
             for head in ("continuous", "dqn")}
    return {"imitation": first, **paths}


def test_training_loops_write_loadable_checkpoints(tiny):
    history = tiny["imitation"]["history"]
    assert len(history) == 2
    assert [row["learning_rate"] for row in history] == pytest.approx([1e-3, 1e-4])  # the cosine decay's two ends
    for head in ("continuous", "dqn"):
        data = load_checkpoint(tiny[head]["checkpoint"], "hierarchical")
        assert data["kind"] == "subgoals" and data["head"] == head
        assert "RL" in data["info"]["trained_by"]
        assert tiny[head]["history"] and tiny[head]["history"][-1]["updates"] > 0


def test_clearance_loss_penalises_sub_goals_nearer_the_sphere_than_the_teachers():
    """DAgger's optional clearance term: zero for the teacher's own sub-goals and for moving away from the sphere,
    ((d / MAX_STEP) ** 2) per segment for moving d toward it from where the teacher keeps the tip."""
    env = train.SubgoalEnv(4, 3, None, 1, **train.TASKS["obstacles"])
    x, label = env.features(), torch.zeros(4, 3, 3)
    centre = x[..., sg.SLOTS_AT : sg.SLOTS_AT + 3]  # (the nearest sphere's centre from every tip)
    toward = 0.1 * centre / centre.norm(dim=-1, keepdim=True)
    assert torch.allclose(train._closer(x, toward, label), torch.full((4,), 3 * (0.1 / sg.MAX_STEP) ** 2))
    assert float(train._closer(x, -toward, label).abs().max()) == 0.0
    assert float(train._closer(x, label, label).abs().max()) == 0.0
    gap = centre.norm(dim=-1) - x[..., sg.SLOTS_AT + 6]  # each tip's gap to the sphere; counted from 0.05 m nearer:
    within = train._closer(x[:1, :1], toward[:1, :1], label[:1, :1], within=float(gap[0, 0]) - 0.05)
    assert float(within) == pytest.approx((0.05 / sg.MAX_STEP) ** 2, rel=1e-4)
    free = train.SubgoalEnv(2, 3, None, 1)  # no obstacle slots filled: nothing to keep clear of
    assert float(train._closer(free.features(), toward[:2], label[:2]).abs().max()) == 0.0


@pytest.mark.parametrize("bad", [{"clearance_weight": -1.0}, {"clearance_weight": float("nan")},
                                 {"clearance_within": 0.0}])
def test_imitation_settings_are_validated(bad):
    with pytest.raises(ValueError, match="clearance"):
        train.imitate(config=train.ImitationConfig(rounds=1, **bad), log_dir=None, progress=False)
    with pytest.raises(ValueError, match="continuous head"):
        train.imitate(config=train.ImitationConfig(rounds=1, clearance_weight=1.0), log_dir=None, progress=False,
                      head="dqn")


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
    coordinator = sg.LearnedCoordinator(sg.SubgoalNet(), 4)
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


def _forbid(monkeypatch):
    """Every IK solver, Jacobian and planner of the package (and Pinocchio's Jacobians) raises when called."""
    def boom(*_, **__):
        raise AssertionError("an IK solver, Jacobian or planner ran inside act()")

    for owner, names in ((kinematics.ArmKinematics, ("solve_ik", "jacobian", "reach_distance")),
                         (kinematics, ("dls_step",)), (ik, ("solve_ik",)),
                         (ik.IKPlanner, ("__call__", "plan", "plan_angles")),
                         (avoid.ClearancePlanner, ("plan_angles",)),
                         (ik.SegmentIKExpert, ("solve", "act")), (ik.DLSSegmentController, ("act_one",)),
                         (oracle, ("plan", "subgoals")), (fabrik, ("fabrik",)),
                         (pin, ("computeJointJacobians", "computeFrameJacobian", "getFrameJacobian",
                                "getJointJacobian", "computeJointJacobian"))):
        for name in names:
            monkeypatch.setattr(owner, name, boom)


@pytest.mark.parametrize("n, cfg", [(4, {}), (5, {"num_obstacles": 1}), (4, {"joint_failures": 2})])
def test_shipped_hierarchy_acts_with_no_ik(monkeypatch, n, cfg):
    controller = agents.load("default", kind="hierarchical", num_segments=n)
    assert isinstance(controller.coordinator, sg.LearnedCoordinator)
    env = sae.parallel_env(num_segments=n, **cfg)
    obs, _ = env.reset(seed=11)
    controller.reset()
    _forbid(monkeypatch)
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
    rl = train.RLConfig(env_steps=5, num_arms=4, sizes=(2,), warmup=1, batch=4)
    out = train.joint(tiny["continuous"]["checkpoint"], rounds=1, ppo_iterations=1, rl=rl, num_envs=4,
                      num_segments=2, log_dir=str(tmp_path), mix=({},), progress=False)
    data = load_checkpoint(out["checkpoint"], "hierarchical")
    assert data["info"]["local_source"] == out["local"] and out["local"].endswith(".pt")
    controller = agents.load(out["checkpoint"], kind="hierarchical", num_segments=3)
    obs, _ = sae.parallel_env(num_segments=3).reset(seed=0)
    assert set(controller.act(obs)) == {COORDINATOR, "segment_0", "segment_1", "segment_2"}


def test_subgoals_cli_smoke(tmp_path, capsys):
    code = main(["train", "subgoals", "--iterations", "1", "--env-steps", "5", "--num-envs", "4", "--sizes", "2",
                 "--mix", "free", "--num-segments", "2", "--log-dir", str(tmp_path), "--threads", "1",
                 "--teacher-influence", "0.5"])
    assert code == 0
    assert '"success_rate"' in capsys.readouterr().out
    assert (tmp_path / "subgoals_continuous.pt").is_file()
    info = torch.load(tmp_path / "subgoals_imitation_continuous.pt", weights_only=False)["info"]
    assert info["config"]["teacher_influence"] == 0.5


def test_bad_goal_setter_checkpoints(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot be read"):
        agents.load(str(bad), kind="hierarchical")
    torch.save({"kind": "subgoals", "state_dict": {}, "local": {}, "head": "continuous", "features": 3,
                "bins": list(sg.BINS), "max_step": sg.MAX_STEP, "hidden": 8}, bad)
    with pytest.raises(ValueError, match="another version"):
        agents.load(str(bad), kind="hierarchical")
    with pytest.raises(ValueError, match="head"):
        sg.build("ppo")
