"""RLlib multi-agent PPO: one shared segment policy and a coordinator policy, on a local Ray cluster.

RLlib's own ``ParallelPettingZooEnv`` adapter wraps ``segmented_arm_env.parallel_env(...)`` (no wrapper of ours),
with ``coordinator_action="continuous_flat"`` (the coordinator's ``Box(3N,)`` world tip targets; RLlib rejects the
default ``Box(N, 3)``) or ``"discrete"`` (``Discrete(7)``). Two policies, on RLlib's new API stack (RLModules,
EnvRunners, a local Learner): ``coordinator`` for ``coordinator_0`` and ``segment`` shared by every
``segment_<i>``. ``main()`` runs training iterations and returns the results' env-runner and learner numbers.

"Past one machine": with ``--cluster`` (the default of the script) the example starts a Ray head node of its own
on loopback (``ray start --head --block --node-ip-address 127.0.0.1 --port PORT``, a child process), connects
with ``ray.init(address="127.0.0.1:PORT")`` and samples with two remote env runners, exactly as a driver
connects to a multi-machine cluster; at the end it disconnects and stops that head node (its own child process,
by pid; ``ray stop`` is not used since it would stop every Ray process on the machine). With ``--local`` it uses
``ray.init(num_cpus=...)`` in-process instead.

    python examples/clients/rllib_multiagent.py [--iterations 1] [--local] [--coordinator-action discrete]
    python examples/clients/rllib_multiagent.py --address HEAD:6379   # a cluster: `ray start --head --port 6379`
                                                                      # on one machine, `ray start --address
                                                                      # HEAD:6379` on the others
    make test-clients      # tests/clients/test_rllib_multiagent.py: one iteration, local and on the head node
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
# Loopback only: Ray resolves 127.0.0.1 to the machine's routable address (its eth0) for the node, the GCS and
# the driver's bootstrap address unless cluster mode is off. Off, the head node, the driver and the env runners
# all use 127.0.0.1 (ray.init(address=...) and remote actors work as on a cluster; only other machines cannot
# join). For a real multi-machine cluster set RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=1 and drop --node-ip-address.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
# Ray >= 2.5x authenticates with a token; a first local ray.init() would write one to ~/.ray/auth_token and a later
# `ray start` would pick it up while a driver given only an address would not. This process's own random token,
# in the environment that the head node, the driver and every worker share, keeps all three consistent.
if not any(os.environ.get(k) for k in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")):
    os.environ["RAY_AUTH_MODE"] = "token"
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
os.environ.setdefault("RAY_DEDUP_LOGS", "1")

import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig  # noqa: E402
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec  # noqa: E402
from ray.rllib.core.rl_module.rl_module import RLModuleSpec  # noqa: E402
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv  # noqa: E402
from ray.tune.registry import register_env  # noqa: E402

import segmented_arm_env as sae  # noqa: E402

ENV_NAME = "segmented_arm_multiagent"


def env_creator(env_config: dict) -> ParallelPettingZooEnv:
    return ParallelPettingZooEnv(sae.parallel_env(**env_config))


def policy_mapping_fn(agent_id, episode=None, **kwargs) -> str:
    return "coordinator" if agent_id == sae.COORDINATOR else "segment"


def ppo_config(num_segments: int = 2, coordinator_action: str = "continuous_flat", num_env_runners: int = 2,
               batch: int = 200, max_cycles: int = 25) -> PPOConfig:
    env_config = {"num_segments": num_segments, "coordinator_action": coordinator_action, "max_cycles": max_cycles}
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .framework("torch")
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=1, num_cpus_per_env_runner=1,
                     rollout_fragment_length="auto")
        .learners(num_learners=0)
        .multi_agent(policies={"coordinator", "segment"}, policy_mapping_fn=policy_mapping_fn,
                     policies_to_train=["coordinator", "segment"])
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            "coordinator": RLModuleSpec(model_config={"fcnet_hiddens": [64, 64]}),
            "segment": RLModuleSpec(model_config={"fcnet_hiddens": [64, 64]}),
        }))
        .training(train_batch_size_per_learner=batch, minibatch_size=max(batch // 2, 32), num_epochs=1, lr=3e-4)
        .debugging(seed=0, log_level="ERROR")
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def head_node(num_cpus: int = 3, timeout: float = 120.0):
    """A Ray head node on loopback, as a child process (``ray start --block``); yields its address."""
    port = _free_port()
    temp_dir = tempfile.mkdtemp(prefix="ray-segarm-")
    ray_bin = shutil.which("ray", path=os.path.dirname(sys.executable)) or "ray"
    cmd = [ray_bin, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(port),
           "--num-cpus", str(num_cpus), "--include-dashboard", "false", "--disable-usage-stats",
           "--temp-dir", temp_dir]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout
        while True:  # the GCS answers once the head node is up
            if proc.poll() is not None:
                raise RuntimeError(f"ray start exited with {proc.returncode}: {proc.stderr.read()[-2000:]}")
            with socket.socket() as s:
                s.settimeout(1.0)
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            if time.monotonic() > deadline:
                raise TimeoutError(f"no Ray head node at {address} after {timeout:.0f} s")
            time.sleep(0.5)
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        proc.terminate()  # ray start --block stops the node's processes when it is signalled
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)


def train(iterations: int = 1, **cfg) -> dict:
    """Builds PPO on the already-initialised Ray and trains; returns numbers from the last result."""
    if __name__ != "__main__":  # imported (a test, a notebook): the env runners cannot import this script by name,
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # so its functions travel by value
    register_env(ENV_NAME, env_creator)
    algo = ppo_config(**cfg).build_algo()
    try:
        for _ in range(iterations):
            result = algo.train()
        learners = result["learners"]
        module = algo.get_module("segment")
        out = {
            "iterations": result["training_iteration"],
            "env_steps": result["env_runners"]["num_env_steps_sampled_lifetime"],
            "agent_steps": dict(result["env_runners"].get("num_agent_steps_sampled_lifetime", {})),
            "episode_return_mean": result["env_runners"].get("episode_return_mean", math.nan),
            "policy_loss": {p: float(learners[p]["policy_loss"]) for p in ("coordinator", "segment")},
            "vf_loss": {p: float(learners[p]["vf_loss"]) for p in ("coordinator", "segment")},
            "num_remote_env_runners": algo.env_runner_group.num_remote_env_runners(),
            "segment_obs_space": module.observation_space.shape,
            "segment_action_space": module.action_space.shape,
            "nodes": [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]],
        }
    finally:
        algo.stop()
    return out


def main(iterations: int = 1, cluster: bool = True, num_segments: int = 2, coordinator_action: str = "continuous_flat",
         num_env_runners: int = 2, batch: int = 200, address: str | None = None) -> dict:
    """Train on a head node of our own (``cluster``), in-process, or on the running cluster at ``address``."""
    cfg = dict(num_segments=num_segments, coordinator_action=coordinator_action, num_env_runners=num_env_runners,
               batch=batch)
    if address is not None:  # a cluster someone started: `ray start --head --port 6379`, then workers join it
        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        try:
            out = train(iterations, **cfg)
        finally:
            ray.shutdown()
        out["address"] = address
    elif cluster:
        with head_node(num_cpus=num_env_runners + 1) as address:
            ray.init(address=address, logging_level="ERROR", log_to_driver=False)
            out = train(iterations, **cfg)
            out["address"] = address
    else:
        ray.init(num_cpus=num_env_runners + 1, logging_level="ERROR", log_to_driver=False, include_dashboard=False)
        try:
            out = train(iterations, **cfg)
        finally:
            ray.shutdown()
        out["address"] = "local"
    print(f"RLlib PPO ({out['address']}, {out['num_remote_env_runners']} env runners): {out['iterations']} "
          f"iteration(s), {out['env_steps']} env steps, policy losses {out['policy_loss']}, "
          f"vf losses {out['vf_loss']}")
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=1)
    p.add_argument("--local", action="store_true", help="in-process ray.init instead of a head node")
    p.add_argument("--segments", type=int, default=2)
    p.add_argument("--coordinator-action", default="continuous_flat", choices=["continuous_flat", "discrete"])
    p.add_argument("--batch", type=int, default=400)
    p.add_argument("--address", default=None, help="a running Ray cluster (HEAD:PORT) to train on instead")
    a = p.parse_args()
    main(a.iterations, not a.local, a.segments, a.coordinator_action, batch=a.batch, address=a.address)
