import os

import pinocchio as pin
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)  # (two test workers on two cores: more threads per worker only contend)


@pytest.fixture
def forbid_planners(monkeypatch):
    """A call that makes every IK solver, Jacobian, planner, expert and oracle of the package (and Pinocchio's
    Jacobians) raise from then on: what a learned controller's ``act()`` or a reward-only recipe must never call."""
    from agents.experts import avoid, fabrik, ik
    from segmented_arm_env.engine import oracle
    from segmented_arm_env.robot import kinematics

    def boom(*_, **__):
        raise AssertionError("an IK solver, Jacobian, planner or expert ran")

    def forbid() -> None:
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

    return forbid
