"""The segarm CLI, the scripted reference controllers and the demo."""

import csv
import json

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image, ImageSequence

import agents
import segmented_arm_env as sae
from agents.checkpoints import SHIPPED
from agents.cli import main
from agents.evaluation import evaluate, reach, summary
from agents.evaluation.protocols import reach_controller
from agents.evaluation.rollout import HOLD, recording_env
from agents.experts.ik import solve_ik
from agents.policies.fields import SEGMENT_FIELDS
from agents.policies.hierarchical import scripted as ScriptedController


def test_ik_reaches_random_goals():
    kin = sae.ArmKinematics(sae.ArmSpec(num_segments=4))
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(10):
        goal = kin.tip_positions(rng.uniform(kin.spec.lower, kin.spec.upper))[-1]
        q = solve_ik(kin, goal, np.zeros(24))
        errors.append(np.linalg.norm(kin.tip_positions(q)[-1] - goal))
        assert np.all(q >= kin.spec.lower) and np.all(q <= kin.spec.upper)
    assert np.median(errors) < 1e-3


@pytest.mark.parametrize("n, env_frame, frame", [(2, "world", "base"), (4, "world", "base"),
                                                  (4, "world", "world"), (4, "base", "base"), (10, "world", "base")])
def test_scripted_hierarchy_reaches_goals(n, env_frame, frame):
    """Base-frame sub-goals, relayed in a world-frame env or through a base-frame env; world-frame ones."""
    env = sae.parallel_env(num_segments=n, subgoal_frame=env_frame)
    stats = summary(evaluate(env, ScriptedController(env, frame), episodes=10, seed=100, progress=False), n)
    assert stats["success_rate"] >= 0.8, stats


@pytest.mark.parametrize("controller", ["hierarchical", "scripted"])
def test_demo_writes_gif(tmp_path, capsys, controller):
    gif = tmp_path / "demo.gif"
    assert main(["demo", "--controller", controller, "--episodes", "2", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    result = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    assert result["episodes"] == 2 and result["num_segments"] == 4
    assert result["success_rate"] >= 0.5, result  # both reach both goals (in 23 and 17.5 steps on average) measured
    # every episode is in the GIF: its first frame, one a step, and its last held for HOLD frames (25 fps)
    frames = round(result["episodes"] * (result["mean_steps"] + 1 + HOLD))
    assert f"wrote {gif} ({frames} frames, 2 episodes)" in out
    with Image.open(gif) as image:  # (identical frames in a row are stored once, for their summed time)
        shown = sum(image.info["duration"] for _ in ImageSequence.Iterator(image))
    assert shown == pytest.approx(frames * 40, abs=frames)


@pytest.mark.parametrize(("checkpoint", "backend", "suffix"), [("default", "kinematic", ".gif"),
                                                               ("scripted", "mujoco", ".mp4")])
def test_render_writes_a_video(tmp_path, capsys, checkpoint, backend, suffix):

    out = tmp_path / f"rollout{suffix}"
    assert main(["render", checkpoint, "--num-segments", "3", "--backend", backend, "--seed", "2", "--out", str(out),
                 "--width", "96", "--height", "64"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    frames = iio.imread(out)  # (frames, height, width, 3)
    assert result["frames"] == result["steps"] + 1 == len(frames) and frames.shape[1:3] == (64, 96)
    assert result["num_segments"] == 3 and result["backend"] == backend
    assert result["success"] is True, result  # (reached in 32 and 20 steps measured)


def test_bench_json(capsys, tmp_path):
    assert main(["bench", "--quick", "--json", "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {r["backend"] for r in result["env_step"]} == {"kinematic", "mujoco"}
    assert all(r["ratio"] > 0 and r["env_step_us"] > 0 for r in result["env_step"])
    assert all(r["ratio"] > 1 for r in result["env_step"] if r["backend"] == "kinematic")  # FK is part of a step
    assert result["vec_step"][0]["segment_steps_per_s"] > 0
    assert result["training"]["segment_samples_per_s"] > 0 and result["training"]["rows"] == 1024
    with open(result["files"]["env_step"], newline="") as f:  # (the tables also as CSV, markdown and a plot)
        assert [float(r["ratio"]) for r in csv.DictReader(f)] == [r["ratio"] for r in result["env_step"]]
    assert "segment-samples/s" in (tmp_path / "bench.md").read_text() and iio.imread(tmp_path / "bench.png").ndim == 3


def test_bad_input_is_one_line_and_exit_status_2(tmp_path, capsys):
    missing = tmp_path / "missing.pt"
    assert main(["evaluate", str(missing), "--task", "local", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("segarm evaluate: error: checkpoint") and str(missing) in err and "Traceback" not in err
    for args, option in ((["render", "--num-segments", "0"], "--num-segments"),
                         (["evaluate", "default", "--episodes", "0"], "--episodes"),
                         (["evaluate", "default", "--episodes", "-3"], "--episodes"),
                         (["evaluate", "default", "--seed", "-5"], "--seed")):
        with pytest.raises(SystemExit) as exc:  # (argparse: usage, then the option and what it expects)
            main(args)
        assert exc.value.code == 2
        assert f"argument {option}: expected an integer >=" in capsys.readouterr().err
    refused = (("flat", "apg"), ("local", "dqn"), ("coordinator", "td3"), ("hierarchical", "ppo"))
    for what, algo in refused:  # (argparse, before any training: not one of the recipe's, or no --algo there)
        with pytest.raises(SystemExit) as exc:
            main(["train", what, "--algo", algo, "--log-dir", str(tmp_path / what)])
        assert exc.value.code == 2 and "--algo" in capsys.readouterr().err and not (tmp_path / what).exists()
    assert main(["render", "--out", str(tmp_path / "x.webm")]) == 2  # refused before the rollout, nothing written
    assert "expected a .gif or .mp4 path" in capsys.readouterr().err and not (tmp_path / "x.webm").exists()
    with pytest.raises(ValueError, match="episodes"):
        reach(lambda env: None, 2, episodes=0)
    with pytest.raises(ValueError, match="num_segments"):
        agents.load("default", kind="local", num_segments=0)


def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "bench" in capsys.readouterr().out


@pytest.mark.parametrize("checkpoint", ["default", "scripted"])
def test_recordings_draw_the_subgoals_the_segments_chase(checkpoint):
    """A controller that would relay base-frame sub-goals through a world-frame env records in a base-frame env: no
    relay rewrites the segments' observations, so the sub-goal markers drawn (``env.subgoals``) are the targets the
    segments chase, carried from their base frames to the world at every step. A flat policy keeps the world-frame
    env."""
    make, _, _ = reach_controller(checkpoint, 3)
    env, controller = recording_env(make, num_segments=3)
    assert env.cfg.subgoal_frame == "base" and controller.relay is None and env.render_mode == "rgb_array"
    kin = sae.ArmKinematics(env.cfg.arm)
    obs, _ = env.reset(seed=1)
    controller.reset()
    steps = 0
    while env.agents:
        obs, *_ = env.step(controller.act(obs))
        steps += 1
        bases = np.concatenate([np.eye(4)[None], kin.tip_frames(env.joint_angles)[:-1]])
        observed = np.stack([obs[f"segment_{i}"][SEGMENT_FIELDS["subgoal"]] for i in range(3)])
        world = np.einsum("nij,nj->ni", bases[:, :3, :3], observed) + bases[:, :3, 3]
        np.testing.assert_allclose(env.subgoals, world, atol=1e-5)
    assert steps > 10  # (several decisions)
    flat, _ = recording_env(reach_controller(str(SHIPPED / "flat_ppo.pt"), 4)[0], num_segments=4)
    assert flat.cfg.subgoal_frame == "world"
