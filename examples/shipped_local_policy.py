"""The shipped shared local policy driving arms of 4 and 8 segments, with the IK-oracle coordinator.

    python examples/shipped_local_policy.py
"""

import agents
from agents.evaluation import hold_and_move_last, reach
from agents.policies import ik_hierarchy


def hierarchy(env):
    return ik_hierarchy(env, agents.load("default", num_segments=env.num_segments))


for n in (4, 8):
    print(n, "segments, hold + move last:", hold_and_move_last(agents.load("default", num_segments=n), n, 20))
    print(n, "segments, reach:", reach(hierarchy, n, 20))
