"""The batched views for rsl-rl: thousands of arms in one torch engine (CPU or CUDA).

``LocalSegmentsVecEnv``: every segment of every arm is one row (B arms x N segments), all driven by one shared
local policy on random sub-goals (the local pre-training task). ``FlatArmVecEnv``: one row per arm, 6N actions.
Both run the same :class:`~segmented_arm_env.engine.ArmEngine` as the single envs, with torch arrays and the
batched torch FK.
"""

from __future__ import annotations

import torch
from array_api_compat import array_namespace
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from ..config import EnvConfig, make_config
from ..engine import ArmEngine
from ..engine.observations import ArmFields
from ..robot.torch_kinematics import TorchArmFK
from ..tasks import local as local_task


class TorchArm:
    """B arms of the engine on torch with the batched FK and a seeded ``torch.Generator``."""

    def __init__(self, cfg: EnvConfig, num_arms: int, device="cpu", dtype=torch.float32, seed: int = 0,
                 subgoals: bool = True):
        if cfg.backend != "kinematic":
            raise ValueError(f"backend: the batched engine runs backend='kinematic' only, got {cfg.backend!r}")
        if isinstance(num_arms, bool) or not isinstance(num_arms, int) or num_arms < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_arms!r}")
        self.device, self.dtype = torch.device(device), dtype
        self.fk = TorchArmFK(cfg.arm, self.device, dtype)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        like = torch.zeros(1, dtype=dtype, device=self.device)
        self.engine = ArmEngine(cfg, num_arms, array_namespace(like), like, self.fk.frames_and_local,
                                self.fk.segment_frames, self.uniform, None, subgoals=subgoals)
        self.engine.reset()

    def uniform(self, shape) -> torch.Tensor:
        return torch.rand(shape, generator=self.generator, dtype=self.dtype, device=self.device)


class Buffers:
    """Output tensors reused once nothing outside holds them any more (CPU only).

    A fresh tensor above glibc's mmap threshold is page-faulted in on every step (for large batches the faults
    cost more than writing it). The pool keeps each buffer and hands out
    a view of it, so that the handed-out tensor itself, any view of it and any TensorDict holding either count as
    users of its storage; a buffer is handed out again only when its storage has no user left but the pool, so
    kept observations never change. At most ``size`` buffers per name; past that, or without PyTorch's storage use
    count, fresh ones.
    """

    def __init__(self, device: torch.device, size: int = 3):
        self.device, self.size, self.pool = device, size, {}
        self.enabled = self.device.type == "cpu" and hasattr(torch._C, "_storage_Use_Count")

    @staticmethod
    def users(t: torch.Tensor) -> int:
        return torch._C._storage_Use_Count(t.untyped_storage()._cdata)

    def empty(self, name: str, shape: tuple[int, ...], dtype: torch.dtype) -> torch.Tensor:
        if not self.enabled:
            return torch.empty(shape, dtype=dtype, device=self.device)
        pool = self.pool.setdefault(name, [])
        inference = torch.is_inference_mode_enabled()  # (an inference tensor takes in-place writes in that mode only)
        free = [i for i, (t, alone) in enumerate(pool) if self.users(t) <= alone]
        for i in free:
            t = pool[i][0]
            if t.shape == shape and t.dtype == dtype and (inference or not t.is_inference()):
                return t.view(shape)
        t = torch.empty(shape, dtype=dtype, device=self.device)
        entry = (t, self.users(t))
        if free:  # a free buffer that does not fit (shape, mode) makes room
            pool[free[0]] = entry
        elif len(pool) < self.size:
            pool.append(entry)
        return t.view(shape)


def _check_actions(actions, shape: tuple[int, int]) -> torch.Tensor:
    if not isinstance(actions, torch.Tensor):
        raise TypeError(f"actions: expected a torch.Tensor of shape {shape}, got {type(actions).__name__}")
    if actions.is_complex():
        raise TypeError(f"actions: expected real values (shape {shape}, in [-1, 1]), got dtype {actions.dtype}")
    if tuple(actions.shape) != shape:
        raise ValueError(f"actions: expected shape {shape} (rows x actions) in [-1, 1], got {tuple(actions.shape)}")
    actions = actions.detach()  # (the env is data: no gradient flows through it, and none may reach its state)
    if not torch.isfinite(actions.sum()) and not torch.isfinite(actions).all():  # (one reduction when all is well)
        raise ValueError(f"actions: must be finite (shape {shape}, in [-1, 1]); got NaN or inf")
    return actions


def _usable_device(device) -> torch.device:
    """``torch.device(device)``, checked by allocating on it: a ``ValueError`` says why it cannot be used."""
    try:
        out = torch.device(device)
        torch.empty(0, device=out)
    except (RuntimeError, AssertionError, TypeError) as exc:  # unknown type, CPU-only build, no such index
        raise ValueError(f"device: {device!r} cannot be used here ({exc}); "
                         f"CUDA available: {torch.cuda.is_available()}; use device='cpu'") from exc
    return out


LOG_TERMS_EVERY = 8


class ArmVecEnv(VecEnv):
    """What the rsl-rl views share: config, engine, episode bookkeeping (one episode length per arm)."""

    def __init__(self, num_envs: int, num_segments: int, device, seed: int, subgoals: bool, **cfg):
        self.cfg: EnvConfig = make_config(num_segments=num_segments, **cfg)
        if self.cfg.observation_mode != "state":
            raise ValueError(f"observation_mode: the batched views observe states ('state'), got "
                             f"{self.cfg.observation_mode!r}; images come from the Gymnasium and PettingZoo views")
        self.num_arms, self.num_segments = num_envs, self.cfg.num_segments
        self.num_envs = num_envs  # rows: one per arm (the local view has one per segment)
        self.device = _usable_device(device)
        self._arm = TorchArm(self.cfg, num_envs, self.device, seed=seed, subgoals=subgoals)
        self.engine = self._arm.engine
        self._steps, self.engine.log_terms = 0, True  # (reward terms are logged every LOG_TERMS_EVERY-th step)
        self.max_episode_length = self.cfg.max_cycles

    def _finish(self, out, reset: bool = True) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """Reset finished arms (unless ``reset`` is false); return per-arm dones, time-outs and the metrics of this
        step."""
        done = out.terminated | out.truncated
        self.last_success, self.last_distance = out.success, out.distance  # the outcome before the resets
        time_outs = out.truncated & ~out.terminated
        log = {"/distance_to_goal": out.distance.mean()}
        if self.engine.hazards.checks:
            log["/collision"] = out.collision.float().mean()
        if self.engine.log_terms:  # (the rewards this view pays: the segments', or the goal's)
            for name, value in self.engine.reward_log.items():
                log[f"/reward/{name}"] = (value[:, : self.num_segments] if self.engine.subgoals and value.shape[1] > 1
                                          else value[:, -1:]).float().mean()
        self._steps += 1
        self.engine.log_terms = self._steps % LOG_TERMS_EVERY == 0
        if done.any():  # (no arm finished: nothing to reset)
            log["/episode_success"] = out.success[done].float().mean()
            if reset:
                self.engine.reset(torch.nonzero(done)[:, 0])
        return done, time_outs, log

    def reset(self) -> tuple[TensorDict, dict]:
        self.engine.reset()
        return self.get_observations(), {}

    def fields(self) -> ArmFields:
        """Every arm's record fields as named tensors (views of the live state: copy what you keep)."""
        return self.engine.fields()

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.engine.steps

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.engine.steps[:] = value.to(self.engine.steps)


class SegmentRows:
    """A view whose rows are the segments of its arms: one episode length per arm, shared by its segments' rows."""

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.engine.steps.repeat_interleave(self.num_segments)

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:  # one length per arm: its first segment's
        self.engine.steps[:] = value.reshape(self.num_arms, self.num_segments)[:, 0].to(self.engine.steps)


class LocalSegmentsVecEnv(SegmentRows, ArmVecEnv):
    """rsl-rl ``VecEnv`` whose rows are the B x N segments of B arms (one shared local policy).

    ``num_envs`` arms are simulated; ``self.num_envs`` is the number of rows, ``num_envs * num_segments``, as
    rsl-rl expects. Observation groups: ``policy`` = a segment's local observation; ``critic`` = that plus its
    arm's global state (a centralised critic); ``policy`` is a view of ``critic``'s first columns (strided: reshape
    or clone it, not ``.view()``), both in a buffer recycled once nothing holds them. All rows of an arm share its
    done and time-out. Sub-goals are
    random, drawn and held in each segment's own base frame, redrawn when reached or after
    ``subgoal_timeout`` steps: the ``"local"`` task (:mod:`segmented_arm_env.tasks.local`), unless another ``task``
    is given. With ``coordinator`` (a callable ``view -> (B, N, 3)`` tip targets in the frame of ``subgoal_frame``,
    reading :meth:`fields`) the sub-goals come from it instead, at every decision of the engine (phase 2b: the local
    policy trains under a coordinator's sub-goals).
    """

    def __init__(self, num_envs: int, num_segments: int = 4, device="cpu", seed: int = 0, coordinator=None,
                 **cfg):
        cfg.setdefault("task", "local")
        if coordinator is not None:
            cfg.update(subgoal_source="coordinator", coordinator_action="continuous")
        self.coordinator = coordinator
        super().__init__(num_envs, num_segments, device, seed, subgoals=True, **cfg)
        self._buffers = Buffers(self.device)
        # a row's critic input: its segment's observation, then its arm's state (as columns of the record); the
        # actor's observation is a view of its first columns
        e, n = self.engine, self.num_segments
        self._obs_dim = e.layout.segment.shape[1]
        state = torch.arange(e.layout.state_size, device=self.device).expand(n, -1)
        self._critic_table = torch.cat([e.tables["segment"].view(n, -1), state], dim=1).reshape(-1)
        self.num_envs = num_envs * self.num_segments
        self.num_actions = 6

    def get_observations(self) -> TensorDict:
        e, rows = self.engine, self.num_envs
        e.states()  # (brings the state's episode progress in the record up to date)
        # every row's critic input in one gather of record columns (float32, as observations are), recycled
        critic = self._buffers.empty("critic", (self.num_arms, self._critic_table.shape[0]), e.dtype)
        critic = torch.index_select(e.record, 1, self._critic_table, out=critic).view(rows, -1)
        return TensorDict({"policy": critic[:, : self._obs_dim], "critic": critic}, batch_size=[rows],
                          device=self.device)

    def step(self, actions: torch.Tensor):
        actions = _check_actions(actions, (self.num_envs, 6))
        e = self.engine
        hits, misses = e.subgoal_hits.sum(), e.subgoal_misses.sum()
        coord = self.coordinator(self) if self.coordinator is not None and bool(e.decision.any()) else None
        out = e.step(actions.reshape(self.num_arms, self.num_segments, 6).to(e.dtype), coord)
        self.last_subgoal_distance = out.subgoal_distance  # (B, N): to the sub-goals in force before any redraw
        done, time_outs, log = self._finish(out)
        new_hits, new_misses = e.subgoal_hits.sum() - hits, e.subgoal_misses.sum() - misses
        log["/subgoal_distance"] = out.subgoal_distance.mean()
        log["/subgoal_reached"] = out.subgoal_reached.float().mean()
        log["/subgoal_hits"] = new_hits / self.num_envs  # sub-goals reached per row and step
        log["/subgoal_misses"] = new_misses / self.num_envs  # sub-goals timed out per row and step
        n = self.num_segments
        extras = {"time_outs": time_outs.repeat_interleave(n), "log": log}
        return self.get_observations(), out.segment_reward.reshape(-1), done.repeat_interleave(n), extras

    def random_subgoals(self, k: int) -> torch.Tensor:
        """(k, 3) tips of random configurations of one segment, in its own base frame (the local task's draw, from
        this env's generator)."""
        return local_task.draw(self.engine, k)

    def subgoal_counts(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, N) per segment: random sub-goals reached and timed out so far, and the current one's age (steps)."""
        e = self.engine
        return e.subgoal_hits, e.subgoal_misses, e.subgoal_age


class FlatArmVecEnv(ArmVecEnv):
    """rsl-rl ``VecEnv`` with one row per arm and 6N actions (the flat baseline on the same task).

    Observation ``policy`` (and ``critic``): :data:`segmented_arm_env.engine.record.FLAT_VEC` (joint angles (6N),
    tips (3N), goal (3), goal - end effector (3)), then the obstacle slots and health flags where the env has them.
    """

    def __init__(self, num_envs: int, num_segments: int = 4, device="cpu", seed: int = 0, **cfg):
        super().__init__(num_envs, num_segments, device, seed, subgoals=False, **cfg)
        self.num_actions = 6 * self.num_segments
        self._table = torch.as_tensor(self.engine.layout.flat, device=self.device)  # record.Shape.flat(vec=True)
        self._buffers = Buffers(self.device)

    def get_observations(self) -> TensorDict:
        e, b = self.engine, self.num_arms
        obs = self._buffers.empty("policy", (b, self._table.shape[0]), e.dtype)
        obs = torch.index_select(e.record, 1, self._table, out=obs)
        return TensorDict({"policy": obs, "critic": obs}, batch_size=[b], device=self.device)

    def step(self, actions: torch.Tensor):
        actions = _check_actions(actions, (self.num_envs, self.num_actions))
        e = self.engine
        out = e.step(actions.reshape(self.num_arms, self.num_segments, 6).to(e.dtype))
        done, time_outs, log = self._finish(out)
        return self.get_observations(), out.global_reward, done, {"time_outs": time_outs, "log": log}


__all__ = ["ArmVecEnv", "Buffers", "FlatArmVecEnv", "LocalSegmentsVecEnv", "TorchArm"]
