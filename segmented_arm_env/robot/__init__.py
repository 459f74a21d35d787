"""The robot: what an arm is and where its links are, independent of any task or env.

``spec`` (:class:`ArmSpec`, :class:`SegmentSpec`), ``models`` (the Pinocchio and MuJoCo models built in memory from
one spec), ``kinematics`` (Pinocchio FK, Jacobians, IK), ``torch_kinematics`` (the batched torch FK held equal to
it), ``geometry`` (clearances between link capsules, spheres, the floor) and ``kernels`` (the compiled numba
versions of the hot geometry). Depends only on :mod:`segmented_arm_env.maths`; imported by every layer above.
"""
