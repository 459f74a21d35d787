"""Batched forward kinematics in torch (CPU or CUDA), held equal to Pinocchio by the tests.

All B x N segments are computed at once in their own base frames (6 joint steps), then chained base to tip
(N steps of broadcast column products over the batch).
"""

from __future__ import annotations

import numpy as np
import torch

from . import kernels
from .spec import NUM_JOINTS, ArmSpec, SegmentSpec


def _skew(axis: np.ndarray) -> np.ndarray:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _homogeneous(rot: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
    out = torch.zeros(*rot.shape[:-2], 4, 4, dtype=rot.dtype, device=rot.device)
    out[..., :3, :3] = rot
    out[..., :3, 3] = pos
    out[..., 3, 3] = 1.0
    return out


class TorchSegmentFK:
    """FK of one segment, batched: (M, 6) joint angles -> (M, 4, 4) tip frames in the segment's base frame.

    Rotations are kept as three column tensors stored component-major, (3, M), so every product is a long
    contiguous vector operation: a joint about a principal axis updates two columns with four products (no
    batched 3x3 matmuls, which are slow on CPU); other axes use Rodrigues' formula through single GEMMs with
    the constant axis matrices.
    """

    def __init__(self, segment: SegmentSpec, device="cpu", dtype=torch.float32):
        self.device, self.dtype = torch.device(device), dtype
        self.axes = [a if isinstance(a, str) else None for a in segment.axes]
        axes = segment.axis_vectors
        for k, a in enumerate(axes):  # a vector along a principal axis takes the fast path
            if self.axes[k] is None and np.count_nonzero(np.abs(a) > 1e-12) == 1 and a.max() > 0:
                self.axes[k] = "xyz"[int(np.argmax(a))]
        self.k1 = self._t(np.stack([_skew(a) for a in axes]))  # Rodrigues: R = I + sin K + (1 - cos) K^2
        self.k2 = self.k1 @ self.k1
        placements = segment.joint_placements
        self.offsets = [self._offset(p[:3, 3]) for p in placements]
        self.rotations = [None if np.allclose(p[:3, :3], np.eye(3)) else self._t(p[:3, :3]) for p in placements]
        tip = segment.tip_placement
        self.tip_offset = self._offset(tip[:3, 3])
        self.tip_rotation = None if np.allclose(tip[:3, :3], np.eye(3)) else self._t(tip[:3, :3])
        self.eye = torch.eye(3, dtype=dtype, device=self.device)

    def _t(self, x) -> torch.Tensor:
        return torch.as_tensor(np.asarray(x), dtype=self.dtype, device=self.device)

    @staticmethod
    def _offset(t: np.ndarray) -> list[tuple[int, float]]:
        return [(m, float(v)) for m, v in enumerate(t) if v != 0.0]

    def rotation_translation(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(M, 6) -> tip rotation (M, 3, 3) and position (M, 3) in the segment's base frame."""
        cols, pos = self.columns(q.T.contiguous())
        return _matrix(cols), pos.T

    def columns(self, q: torch.Tensor, joints: list | None = None) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Component-major (6, M) joint angles -> the tip rotation's three columns and its position, each (3, M);
        every joint's origin (3, M) is appended to ``joints`` when given."""
        m = q.shape[1]
        sin, cos = torch.sin(q), torch.cos(q)
        cols = [self.eye[:, j, None].expand(3, m) for j in range(3)]
        pos = torch.zeros(3, m, dtype=q.dtype, device=q.device)
        for k in range(NUM_JOINTS):
            pos = _translate(pos, cols, self.offsets[k])
            if joints is not None:
                joints.append(pos)
            if self.rotations[k] is not None:
                cols = _columns(_matrix(cols) @ self.rotations[k])
            s, c = sin[k], cos[k]
            axis = self.axes[k]
            if axis == "x":
                cols = [cols[0], _rotate(c, s, cols[1], cols[2]), _rotate(c, -s, cols[2], cols[1])]
            elif axis == "y":
                cols = [_rotate(c, -s, cols[0], cols[2]), cols[1], _rotate(c, s, cols[2], cols[0])]
            elif axis == "z":
                cols = [_rotate(c, s, cols[0], cols[1]), _rotate(c, -s, cols[1], cols[0]), cols[2]]
            else:
                rot = _matrix(cols)
                cols = _columns(rot + s[:, None, None] * (rot @ self.k1[k])
                                + (1.0 - c[:, None, None]) * (rot @ self.k2[k]))
        pos = _translate(pos, cols, self.tip_offset)
        if self.tip_rotation is not None:
            cols = _columns(_matrix(cols) @ self.tip_rotation)
        return cols, pos

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        rot, pos = self.rotation_translation(q)
        return _homogeneous(rot, pos)


def _rotate(c: torch.Tensor, s: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``c * a + s * b`` in two kernels."""
    return torch.addcmul(c * a, s, b)


def _translate(pos: torch.Tensor, cols: list[torch.Tensor], offset: list[tuple[int, float]]) -> torch.Tensor:
    for m, v in offset:
        pos = torch.add(pos, cols[m], alpha=v)
    return pos


def _matrix(cols: list[torch.Tensor]) -> torch.Tensor:
    """Three component-major columns (3, M) -> rotation matrices (M, 3, 3)."""
    return torch.stack(cols, dim=-1).permute(1, 0, 2)


def _columns(rot: torch.Tensor) -> list[torch.Tensor]:
    """(M, 3, 3) -> three component-major columns (3, M)."""
    return [rot[:, :, j].T for j in range(3)]


def _kernels(q: torch.Tensor):
    """The compiled kernels for ``q``'s device and dtype (CPU, float32 or float64), else None."""
    if q.device.type != "cpu" or q.dtype not in (torch.float32, torch.float64):
        return None
    return kernels.compiled()


class TorchArmFK:
    """FK of the whole arm, batched: (B, 6N) -> (B, N + 1, 4, 4): the base (identity), then every segment tip."""

    def __init__(self, spec: ArmSpec, device="cpu", dtype=torch.float32):
        self.spec, self.n = spec, spec.num_segments
        self.segment = TorchSegmentFK(spec.segment, device, dtype)
        self._base = torch.eye(4, dtype=dtype, device=self.segment.device)[:3, :, None]  # [I | 0], (3, 4, 1)

    def segment_frames(self, q: torch.Tensor) -> torch.Tensor:
        """(M, 6) -> (M, 4, 4) tips of lone segments."""
        return self.segment(q)

    def chain_frames(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 6N) -> (B, N + 1, 4, 4) homogeneous frames."""
        top = self.frames_and_local(q)[0]
        bottom = torch.zeros_like(top[:, :, :1])
        bottom[..., 3] = 1.0
        return torch.cat([top, bottom], dim=2)

    def frames_and_local(self, q: torch.Tensor, joints: bool = False) -> tuple:
        """(B, 6N) -> the chain's top rows ``[R | t]`` (B, N + 1, 3, 4) (the bottom row of a frame is constant: it is
        neither stored nor multiplied) and every tip in its segment's base frame (B, N, 3), a by-product; with
        ``joints``, also every joint origin then the end effector (B, 6N + 1, 3): the link capsules' end points (on
        the CPU with numba, a view of coordinate planes (3, 6N + 1, B), the layout the compiled checks read)."""
        b, n = q.shape[0], self.n
        # every segment of every arm at once, component-major and segment-major: column i * B + b
        local_joints = [] if joints else None
        cols, pos = self.segment.columns(q.reshape(b, n, NUM_JOINTS).permute(2, 1, 0).reshape(NUM_JOINTS, n * b),
                                         local_joints)
        # world and local frames, component-major: acc[i, row, col] and local[row, col, i] are (B,) vectors
        acc = torch.empty(n + 1, 3, 4, b, dtype=q.dtype, device=q.device)
        acc[0] = self._base.to(q.dtype)
        local = torch.empty(3, 4, n, b, dtype=q.dtype, device=q.device)
        for j, col in enumerate((*cols, pos)):
            local[:, j] = col.reshape(3, n, b)
        for i in range(n):  # world_{i+1} = world_i @ local_i: all four columns at once, then the translation
            w, m, top = acc[i], local[..., i, :], acc[i + 1]
            torch.addcmul(torch.addcmul(w[:, 0:1] * m[0:1], w[:, 1:2], m[1:2]), w[:, 2:3], m[2:3], out=top)
            top[:, 3] += w[:, 3]
        chain, local = acc.permute(3, 0, 1, 2), pos.reshape(3, n, b).permute(2, 1, 0)
        if not joints:
            return chain, local
        # joint k of segment i in the world: R_i p + t_i, with the segment's base frame acc[i] (component-major)
        kern = _kernels(q)
        if kern is not None:  # (CPU: one compiled pass into coordinate planes (3, 6N + 1, B); the points their view)
            planes = torch.empty(3, n * NUM_JOINTS + 1, b, dtype=q.dtype)
            kern.world_joints(tuple(j.numpy() for j in local_joints), acc.numpy(), planes.numpy())
            return chain, local, planes.permute(2, 1, 0)
        p = torch.stack(local_joints).reshape(NUM_JOINTS, 3, n, b)  # (joint, xyz, segment, arm)
        w = acc[:n]  # (segment, row, col, arm)
        world = (w[None, :, :, 0] * p[:, 0, :, None] + w[None, :, :, 1] * p[:, 1, :, None]
                 + w[None, :, :, 2] * p[:, 2, :, None] + w[None, :, :, 3])  # (joint, segment, xyz, arm)
        points = torch.cat([world.permute(3, 1, 0, 2).reshape(b, n * NUM_JOINTS, 3), chain[:, -1:, :, 3]], dim=1)
        return chain, local, points

    def differentiable(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`frames_and_local` out of place, for autograd (the fast path writes into buffers): (B, 6N) ->
        every segment's base frame ``[R | t]`` (B, N, 3, 4), the world tips (B, N, 3), every tip in its segment's
        base frame (B, N, 3) and the link points (B, 6N + 1, 3)."""
        b, n = q.shape[0], self.n
        origins = []
        cols, pos = self.segment.columns(q.reshape(b, n, NUM_JOINTS).permute(2, 1, 0).reshape(NUM_JOINTS, n * b),
                                         origins)

        def per_segment(v: torch.Tensor) -> torch.Tensor:  # component-major (3, N * B) -> (B, N, 3)
            return v.reshape(3, n, b).permute(2, 1, 0)

        rot = torch.stack([per_segment(c) for c in cols], dim=-1)  # (B, N, 3, 3)
        local, joints = per_segment(pos), torch.stack([per_segment(o) for o in origins], dim=2)  # (B, N, 6, 3)
        r, t = torch.eye(3, dtype=q.dtype, device=q.device).expand(b, 3, 3), q.new_zeros(b, 3)
        bases, tips, points = [], [], []
        for i in range(n):
            bases.append(torch.cat([r, t[..., None]], dim=-1))
            points.append(joints[:, i] @ r.transpose(1, 2) + t[:, None])
            r, t = r @ rot[:, i], t + (r @ local[:, i, :, None])[..., 0]
            tips.append(t)
        tips = torch.stack(tips, dim=1)
        return torch.stack(bases, dim=1), tips, local, torch.cat([*points, tips[:, -1:]], dim=1)

    def tip_positions(self, q: torch.Tensor) -> torch.Tensor:
        """(B, 6N) -> (B, N, 3) world tip positions."""
        return self.frames_and_local(q)[0][:, 1:, :, 3]
