"""Why the hold task fails on MuJoCo, and a prototype servo that fixes it at N <= 4 (not shipped).

    python benchmarks/studies/servo_computed_torque.py [--bandwidth 200] [--episodes 40]
        [--tasks hold:4 hold:8 reach:16]

First, one hold episode's first step (seed 1000, N = 4) on both backends with the same commands: how far each of the
end segment's joints moved, against the command (the shipped PD servos, ``SegmentSpec.bandwidth``). Then the
protocols with computed-torque servos: the actuator gains set to 0 (they keep the gravity compensation), and in every
substep, between ``mj_step1`` and ``mj_step2``, ``tau = M(q) (w^2 (q_cmd - q) - 2 w qdot) + Coriolis + joint damping``
applied to the joints. A monkeypatch of ``MujocoBackend`` for this script only: limp and stuck joints, force limits
and the instability check are not handled.
"""

import argparse

import mujoco
import numpy as np
import torch

import agents
import segmented_arm_env as sae
from agents.evaluation.protocols import hold_and_move_last, local_subgoals, reach
from agents.policies.local import LocalController
from segmented_arm_env.engine import backends
from segmented_arm_env.views.multiagent import COORDINATOR


def first_step(n: int = 4, seed: int = 1000) -> None:
    moved = {}
    for backend in ("kinematic", "mujoco"):
        env = sae.parallel_env(num_segments=n, subgoal_period=60, max_cycles=60, terminate_on_success=False,
                               backend=backend)
        obs, _ = env.reset(seed=seed)
        controller = LocalController("default", n)
        controller.reset()
        q0, targets = env.joint_angles.copy(), env.tip_positions.copy()
        actions = controller.act(obs)
        actions[COORDINATOR] = targets.astype(np.float32)
        env.step(actions)
        moved[backend] = (env.joint_angles - q0)[-6:]
    print("end segment's joints, first step: commanded (= kinematic)", np.round(moved["kinematic"], 4))
    print("                                  moved on MuJoCo (PD)   ", np.round(moved["mujoco"], 4))


def computed_torque(w: float) -> None:
    """Replace ``MujocoBackend``'s servos by computed torque at bandwidth ``w`` (this process only)."""
    init = backends.MujocoBackend.__init__

    def patched_init(self, spec, frame_skip, obstacle_slots=0):
        init(self, spec, frame_skip, obstacle_slots)
        self.model.actuator_gainprm[:, 0] = 0.0
        self.model.actuator_biasprm[:, :3] = 0.0
        self._acc, self._tau = np.zeros(self.model.nv), np.zeros(self.model.nv)

    def step(self, q_cmd):
        m, d = self.model, self.data
        target = q_cmd.reshape(-1)
        d.ctrl[:] = target
        for _ in range(self.frame_skip):
            mujoco.mj_step1(m, d)
            np.multiply(w * w, target - d.qpos, out=self._acc)
            self._acc -= 2 * w * d.qvel
            mujoco.mj_mulM(m, d, self._tau, self._acc)
            d.qfrc_applied[:] = self._tau + d.qfrc_bias - d.qfrc_gravcomp + m.dof_damping * d.qvel
            mujoco.mj_step2(m, d)
        self._last = d.qpos.copy()
        return self._last.reshape(1, self._n, 6), np.array([not np.isfinite(d.qpos).all()])

    backends.MujocoBackend.__init__, backends.MujocoBackend.step = patched_init, step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bandwidth", type=float, default=200.0, help="computed-torque bandwidth w (rad/s)")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--tasks", nargs="+", default=["hold:4", "hold:8", "local:4", "reach:4", "reach:16"],
                   help="TASK:N, TASK one of hold, local, reach")
    args = p.parse_args()
    torch.set_num_threads(1)
    first_step()
    computed_torque(args.bandwidth)
    for item in args.tasks:
        task, n = item.split(":")
        n, cfg = int(n), {"backend": "mujoco", "progress": False}
        if task == "reach":
            controller = agents.load("default", kind="hierarchical", num_segments=n)
            r = reach(lambda env, c=controller: c, n, args.episodes, args.seed, **cfg)
        elif task == "local":
            r = local_subgoals(LocalController("default", n), n, args.episodes, args.seed, **cfg)
        else:
            r = hold_and_move_last(LocalController("default", n), n, args.episodes, args.seed, **cfg)
        print(f"computed torque, w = {args.bandwidth:g}: {task} N = {n}: {100 * r['success_rate']:.1f}% "
              f"(error {r['mean_final_error']:.4f})", flush=True)


if __name__ == "__main__":
    main()
