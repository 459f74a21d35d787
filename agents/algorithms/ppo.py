"""rsl-rl PPO: the base training config, derived configs, and the runner every PPO recipe uses."""

from __future__ import annotations

import copy

from rsl_rl.runners import OnPolicyRunner

from ..checkpoints import read, write

TRAIN_CFG = {
    "num_steps_per_env": 32,
    "save_interval": 25,
    "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
    "algorithm": {
        "class_name": "PPO", "num_learning_epochs": 5, "num_mini_batches": 4, "clip_param": 0.2, "gamma": 0.97,
        "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.002, "learning_rate": 1e-3, "max_grad_norm": 1.0,
        "schedule": "adaptive", "desired_kl": 0.01,
    },
    "actor": {
        "class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "elu", "obs_normalization": True,
        "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.4},
    },
    "critic": {"class_name": "MLPModel", "hidden_dims": [128, 128], "activation": "elu", "obs_normalization": True},
    "logger": "tensorboard",
}
# the actor's action distributions (rsl-rl's): "gaussian" (unbounded, clipped to [-1, 1] by the env) or "beta"
# (samples and mean inside [-1, 1]: no mass beyond the bounds, where the clip hides a command's effect)
DISTRIBUTIONS = {"gaussian": {"class_name": "GaussianDistribution", "init_std": 0.4},
                 "beta": {"class_name": "BetaDistribution", "action_range": (-1.0, 1.0)}}


def distribution_of(infos: dict) -> str:
    """The :data:`DISTRIBUTIONS` key of the actor a checkpoint's ``infos`` record (checkpoints from before the record:
    Gaussian)."""
    had = infos.get("actor_cfg", {}).get("distribution_cfg", {}).get("class_name", "GaussianDistribution")
    name = next((k for k, v in DISTRIBUTIONS.items() if v["class_name"] == had), None)
    if name is None:
        raise ValueError(f"actor_cfg.distribution_cfg.class_name: expected one of "
                         f"{sorted(v['class_name'] for v in DISTRIBUTIONS.values())}, got {had!r}")
    return name


def ppo_config(hidden_dims: list[int] | None = None, init_std: float | None = None, gamma: float | None = None,
               algorithm: dict | None = None, distribution: str = "gaussian", **top) -> dict:
    """A deep copy of :data:`TRAIN_CFG` with the actor's and critic's ``hidden_dims``, the actor's action
    ``distribution`` (a :data:`DISTRIBUTIONS` key) and its initial noise ``init_std`` (Gaussian), the discount
    ``gamma``, the ``algorithm`` keys given (``num_learning_epochs``, ...) and any top-level keys (``seed``,
    ``obs_groups``, ``num_steps_per_env``, ...) replaced."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution: expected one of {sorted(DISTRIBUTIONS)}, got {distribution!r}")
    cfg = copy.deepcopy(TRAIN_CFG)
    cfg["actor"]["distribution_cfg"] = copy.deepcopy(DISTRIBUTIONS[distribution])
    cfg["algorithm"].update(copy.deepcopy(algorithm or {}))
    if hidden_dims is not None:
        cfg["actor"]["hidden_dims"], cfg["critic"]["hidden_dims"] = list(hidden_dims), list(hidden_dims)
    if init_std is not None:
        if distribution != "gaussian":
            raise ValueError(f"init_std: only for the Gaussian distribution, not {distribution!r}")
        cfg["actor"]["distribution_cfg"]["init_std"] = init_std
    if gamma is not None:
        cfg["algorithm"]["gamma"] = gamma
    cfg.update(top)
    return cfg


class SegarmRunner(OnPolicyRunner):
    """rsl-rl's runner; every checkpoint also records how to rebuild the env and policy (``infos``), and how many
    PPO iterations it holds, so that a resumed run starts with the next one (rsl-rl's ``iter`` is the index of the
    last iteration run, and ``learn`` starts from it: a resumed run would repeat it)."""

    def __init__(self, env, train_cfg: dict, log_dir: str | None, device: str, meta: dict):
        super().__init__(env, train_cfg, log_dir, device)
        self.meta, self.iterations_done, self._learning = meta, 0, False

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        self.current_learning_iteration = self.iterations_done
        self._learning = True
        try:
            super().learn(num_learning_iterations, init_at_random_ep_len)
        finally:
            self._learning = False
        self.iterations_done = self.current_learning_iteration + 1

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl-rl's checkpoint (its keys), written as plain data (:func:`agents.checkpoints.write`)."""
        done = self.current_learning_iteration + 1 if self._learning else self.iterations_done
        write(path, {**self.alg.save(), "iter": self.current_learning_iteration,
                     "infos": {**self.meta, "iterations_done": done, **(infos or {})}})
        self.logger.save_model(path, self.current_learning_iteration)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None):
        """rsl-rl's ``load``, reading the file without running code (:func:`agents.checkpoints.read`)."""
        loaded = read(path)
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = loaded["iter"]
        infos = loaded["infos"]
        done = (infos or {}).get("iterations_done")
        if load_cfg is None or load_cfg.get("iteration"):  # (a checkpoint from before this count: its iter)
            self.iterations_done = self.current_learning_iteration if done is None else done
        return infos
