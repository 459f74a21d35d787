"""The engine: B arms stepped together (numpy for the single envs, torch for the batch), one bookkeeping path.

:class:`ArmEngine` (``arm_engine``) is composed of one mixin per job: ``frames`` (FK and frames), ``episodes``
(resets), ``subgoal_decisions`` (the coordinator's or the IK oracle's sub-goals at a decision), ``stepping`` (the
step and its bookkeeping), ``observations`` (gathers from the record, named fields); ``state`` declares the
attributes they share. ``record`` declares the observation and state layouts; ``hazard_state`` holds the obstacle,
failure and collision state (:attr:`ArmEngine.hazards`) and ``hazards`` fills it in; ``oracle`` is the whole-chain
IK, ``backends`` the numpy FK and MuJoCo physics of the single envs. Built on
:mod:`segmented_arm_env.robot`, :mod:`segmented_arm_env.tasks` and :mod:`segmented_arm_env.config`; the views
(:mod:`segmented_arm_env.views`) drive it.
"""

from .arm_engine import ArmEngine
from .observations import ArmFields
from .stepping import OneStep, StepResult

__all__ = ["ArmEngine", "ArmFields", "OneStep", "StepResult"]
