"""Training, baselines and controllers for segmented_arm_env.

``load(checkpoint="default", kind="local", num_segments=4)`` returns a controller with ``act(observations)``
(PettingZoo dicts) and ``reset()`` for a ``parallel_env`` of that N.
"""

from __future__ import annotations

from .policies.flat import FlatController
from .policies.hierarchical import load_hierarchical
from .policies.local import LocalController


def load(checkpoint: str = "default", kind: str = "local", num_segments: int = 4, device: str = "cpu",
         **options):
    """A trained (or shipped, ``"default"``) controller for a ``parallel_env`` with ``num_segments`` segments.

    ``kind="local"``: the shared local policy; it returns actions for every ``segment_*`` agent and leaves
    ``coordinator_0`` to the caller (world-frame tip targets). ``kind="hierarchical"``: a goal-setter (the
    shipped ``"default"``: the learned one, any N) or a DQN coordinator over IK plans, and the local policy it was
    trained over, playing every agent.
    ``kind="flat"``: a flat PPO or DQN checkpoint (one network for all 6N joints, trained for one N; ``"default"``:
    the shipped flat PPO policy of 4 segments) playing every agent (:class:`agents.policies.flat.FlatController`).
    ``kind="marl"``: a MAPPO or IPPO checkpoint (one shared segment policy on the global reward, no sub-goals; any N)
    playing every agent (:class:`agents.policies.marl.MarlController`).
    ``options`` go to the hierarchical controller: the ``subgoal_frame`` (default ``"world"``),
    ``subgoal_period`` and ``goal_tolerance`` of the env it plays, if not the defaults, and ``local``: a local-policy
    checkpoint for its segments in place of the one it embeds.
    """
    if isinstance(num_segments, bool) or not isinstance(num_segments, int) or num_segments < 1:
        raise ValueError(f"num_segments: expected an integer >= 1, got {num_segments!r}")
    if kind != "hierarchical" and options:
        raise TypeError(f"load(kind={kind!r}): unexpected options {sorted(options)}")
    if kind == "local":
        return LocalController(checkpoint, num_segments, device)
    if kind == "hierarchical":
        return load_hierarchical(checkpoint, num_segments, device, **options)
    if kind == "flat":
        return FlatController(checkpoint, num_segments, device)
    if kind == "marl":  # (imported here: it builds on the goal-setter's features, agents.policies.goal_setter)
        from .policies.marl import MarlController

        return MarlController(checkpoint, num_segments, device)
    raise ValueError(f"kind: expected 'local', 'hierarchical', 'flat' or 'marl', got {kind!r}")


__all__ = ["load"]
