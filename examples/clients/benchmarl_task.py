"""A BenchMARL task for the segmented arm, trained with MAPPO, IPPO and MASAC for a few frames each.

:class:`SegmentedArmTask` (a BenchMARL ``Task`` enum) has two tasks, both built with TorchRL's
``PettingZooWrapper`` around ``segmented_arm_env.parallel_env`` (no wrapper of ours):

* ``SEGMENTS``: the segments-only env (``subgoal_source="random"``): one group ``segments`` of N agents with the
  same 35-float observation and ``Box(-1, 1, (6,))`` action; ``share_policy_params=True`` trains one shared
  segment policy. The global state (``env.state()``) goes to centralised critics (MAPPO, MASAC).
* ``HIERARCHY``: the full env with ``coordinator_action="continuous_flat"`` (the coordinator's ``Box(3N,)`` world
  tip targets): two groups, ``coordinator`` and ``segments``, each with its own policy.

:class:`SegmentedArmClass` is the ``TaskClass`` that BenchMARL asks for the env, its groups and specs; the task's
config is the env's keywords (any ``EnvConfig`` field) plus ``max_cycles``.

    python examples/clients/benchmarl_task.py [--frames 2000] [--algos mappo ippo masac] [--task segments]
    make test-clients      # tests/clients/test_benchmarl_task.py runs each algorithm for a few hundred frames
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from collections.abc import Callable

from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import Callback, Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

import segmented_arm_env as sae

ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}


class SegmentedArmClass(TaskClass):
    """How BenchMARL builds and reads the segmented-arm env (config: ``EnvConfig`` keywords)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], EnvBase]:
        config = copy.deepcopy(self.config)

        def make() -> EnvBase:
            par = sae.parallel_env(**config)
            groups = {"segments": [a for a in par.possible_agents if a != sae.COORDINATOR]}
            if sae.COORDINATOR in par.possible_agents:
                groups = {"coordinator": [sae.COORDINATOR], **groups}
            return PettingZooWrapper(par, group_map=groups, return_state=True, categorical_actions=True,
                                     seed=seed, device=device)

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return self.config["max_cycles"]

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _group_keys(self, env: EnvBase, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_keys(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None  # the per-agent infos stay in the data; BenchMARL need not model them

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "segmented_arm"


class SegmentedArmTask(Task):
    """The segmented-arm tasks (``SegmentedArmTask.SEGMENTS.get_task(config)``; see :data:`DEFAULTS`)."""

    SEGMENTS = None
    HIERARCHY = None

    @staticmethod
    def associated_class():
        return SegmentedArmClass


DEFAULTS = {
    "SEGMENTS": {"num_segments": 2, "subgoal_source": "random", "max_cycles": 20},
    "HIERARCHY": {"num_segments": 2, "coordinator_action": "continuous_flat", "max_cycles": 20},
}


def task(name: str = "segments", **overrides) -> SegmentedArmClass:
    key = name.upper()
    return SegmentedArmTask[key].get_task(config={**DEFAULTS[key], **overrides})


class LossRecorder(Callback):
    """Keeps the mean of each loss term per group after every training step, and the collected batches' rewards."""

    def __init__(self):
        super().__init__()
        self.losses: dict[str, dict[str, float]] = {}
        self.batch_reward: dict[str, float] = {}

    def on_batch_collected(self, batch):
        for group in self.experiment.group_map:
            self.batch_reward[group] = float(batch["next", group, "reward"].mean())

    def on_train_end(self, training_td, group: str):
        self.losses[group] = {k: float(v.mean()) for k, v in training_td.items() if k.startswith("loss")}


def experiment_config(frames: int, folder: str) -> ExperimentConfig:
    """The stock experiment config made tiny: ``frames`` frames in batches of 100, one env, CPU, no logging."""
    cfg = ExperimentConfig.get_from_yaml()
    batch = min(100, frames)
    cfg.max_n_frames = frames
    cfg.max_n_iters = None
    cfg.on_policy_collected_frames_per_batch = batch
    cfg.on_policy_n_envs_per_worker = 1
    cfg.on_policy_n_minibatch_iters = 1
    cfg.on_policy_minibatch_size = batch
    cfg.off_policy_collected_frames_per_batch = batch
    cfg.off_policy_n_envs_per_worker = 1
    cfg.off_policy_n_optimizer_steps = 2
    cfg.off_policy_train_batch_size = 32
    cfg.off_policy_memory_size = 10 * batch
    cfg.off_policy_init_random_frames = 0
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = []
    cfg.create_json = False
    cfg.checkpoint_interval = 0
    cfg.checkpoint_at_end = False
    cfg.save_folder = folder
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    return cfg


def run(algo: str = "mappo", frames: int = 200, task_name: str = "segments", seed: int = 0, **overrides) -> dict:
    """One tiny BenchMARL experiment; returns what it measured (frames, iterations, losses of the last batch)."""
    with tempfile.TemporaryDirectory() as folder:
        recorder = LossRecorder()
        exp = Experiment(task=task(task_name, **overrides), algorithm_config=ALGORITHMS[algo].get_from_yaml(),
                         model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                         seed=seed, config=experiment_config(frames, folder), callbacks=[recorder])
        exp.run()
        out = {"algo": algo, "task": task_name, "frames": exp.total_frames, "iterations": exp.n_iters_performed,
               "groups": sorted(exp.group_map), "losses": recorder.losses, "batch_reward": recorder.batch_reward}
    print(f"BenchMARL {algo} on {task_name}: {out['frames']} frames, {out['iterations']} iterations, "
          f"groups {out['groups']}, losses {out['losses']}")
    return out


def main(frames: int = 200, algos=("mappo", "ippo", "masac"), task_name: str = "segments") -> dict:
    return {a: run(a, frames, task_name) for a in algos}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--algos", nargs="+", default=["mappo", "ippo", "masac"])
    p.add_argument("--task", default="segments", choices=["segments", "hierarchy"])
    a = p.parse_args()
    main(a.frames, a.algos, a.task)
