"""The views: the library interfaces over the engine, views only (no task maths).

``multiagent`` (PettingZoo ``ParallelEnv``: a coordinator over one agent per segment), ``flat_env`` (Gymnasium,
one agent for all 6N joints), ``vec_env`` (rsl-rl ``VecEnv``: :class:`LocalSegmentsVecEnv`, :class:`FlatArmVecEnv`),
``decision_env`` (the coordinator's batched view over a frozen local policy); ``single`` is the one numpy arm the
PettingZoo and Gymnasium views share, ``validation`` their input checks, ``render`` their MuJoCo rendering.
The batched views import torch and rsl-rl: this package imports none of its modules itself.
"""
