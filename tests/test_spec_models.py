"""The arm spec, its Pinocchio and MuJoCo models, and kinematics against independent references."""

import math
import pickle

import mujoco
import numpy as np
import pytest

from segmented_arm_env import ArmKinematics, ArmSpec, SegmentSpec
from segmented_arm_env.robot.models import build_mujoco, tip_name


def rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def analytic_tips(q: np.ndarray, n: int, length: float = 1.0) -> np.ndarray:
    """Independent FK of DESIGN.md section 1: rotate about x, y, x, ... then a link of L/6 along local z."""
    r, p, tips = np.eye(3), np.zeros(3), []
    for i in range(n):
        for k in range(6):
            r = r @ rot("xy"[k % 2], q[6 * i + k])
            p = p + r @ np.array([0, 0, length / 6])
        tips.append(p.copy())
    return np.array(tips)


@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_pinocchio_matches_mujoco_and_analytic(n):
    spec = ArmSpec(num_segments=n)
    kin = ArmKinematics(spec)
    model = build_mujoco(spec)
    data = mujoco.MjData(model)
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tip_name(i)) for i in range(n)]
    rng = np.random.default_rng(n)
    for _ in range(20):
        q = rng.uniform(spec.lower, spec.upper)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        tips = kin.tip_positions(q)
        assert tips.shape == (n, 3)
        np.testing.assert_allclose(tips, data.site_xpos[sites], atol=1e-9)
        np.testing.assert_allclose(tips, analytic_tips(q, n), atol=1e-9)
        frames = kin.tip_frames(q)
        assert frames.shape == (n, 4, 4)
        np.testing.assert_allclose(frames[:, :3, :3], data.site_xmat[sites].reshape(n, 3, 3), atol=1e-9)
        np.testing.assert_allclose(frames[:, :3, 3], tips, atol=1e-12)


def test_default_arm_points_up_and_has_24_dof():
    spec = ArmSpec()
    assert spec.num_segments == 4 and spec.dof == 24
    np.testing.assert_allclose(ArmKinematics(spec).tip_positions(np.zeros(24)), [[0, 0, 1], [0, 0, 2], [0, 0, 3],
                                                                                [0, 0, 4]], atol=1e-12)
    model = build_mujoco(spec)
    assert model.nu == 24 and model.nq == 24 and model.nsite == 4
    np.testing.assert_allclose(model.jnt_range[0], [-math.pi / 2, math.pi / 2])


@pytest.mark.parametrize("n", [1, 4])
def test_jacobian_matches_finite_differences(n):
    kin = ArmKinematics(ArmSpec(num_segments=n))
    q = np.random.default_rng(0).uniform(-1, 1, 6 * n)
    jac = kin.jacobian(q)
    assert jac.shape == (3, 6 * n)
    eps = 1e-6
    fd = np.stack([(kin.tip_positions(q + eps * e)[-1] - kin.tip_positions(q - eps * e)[-1]) / (2 * eps)
                   for e in np.eye(6 * n)], axis=1)
    np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_kinematics_pickles_and_rejects_bad_q():
    kin = pickle.loads(pickle.dumps(ArmKinematics(ArmSpec(num_segments=2))))
    np.testing.assert_allclose(kin.tip_positions(np.zeros(12))[-1], [0, 0, 2])
    with pytest.raises(ValueError, match=r"q: expected shape \(12,\)"):
        kin.tip_positions(np.zeros(11))


@pytest.mark.parametrize("kwargs, field", [
    ({"num_segments": 0}, "num_segments"),
    ({"num_segments": -3}, "num_segments"),
    ({"num_segments": 2.5}, "num_segments"),
])
def test_arm_spec_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ArmSpec(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    ({"axes": ("x", "y", "x")}, "axes"),
    ({"axes": ("x", "y", "x", "y", "x", "q")}, r"axes\[5\]"),
    ({"length": -1.0}, "length"),
    ({"length": 0.0}, "length"),
    ({"link_lengths": (0.1, 0.1, 0.1, 0.1, 0.1, -0.1)}, "link_lengths"),
    ({"joint_limits": ((0.5, 0.5),) * 6}, r"joint_limits\[0\]"),
    ({"joint_limits": ((1.0, -1.0),) * 6}, r"joint_limits\[0\]"),
    ({"mass": 0.0}, "mass"),
    ({"bandwidth": 0.0}, "bandwidth"),
    ({"bandwidth": float("nan")}, "bandwidth"),
])
def test_segment_spec_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SegmentSpec(**kwargs)


def test_custom_segment_axes_and_lengths():
    seg = SegmentSpec(axes=("z", "y", "x", (0, 1, 1), "y", "z"), length=2.0)
    spec = ArmSpec(num_segments=3, segment=seg)
    kin = ArmKinematics(spec)
    model = build_mujoco(spec)
    data = mujoco.MjData(model)
    q = np.random.default_rng(1).uniform(spec.lower, spec.upper)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(kin.tip_positions(q), data.site_xpos, atol=1e-9)
    np.testing.assert_allclose(kin.tip_positions(np.zeros(18))[-1], [0, 0, 6.0], atol=1e-12)


SEGMENT_URDF = """<robot name="seg"><link name="l0"/>
{joints}
<link name="tip_link"/><joint name="fix" type="fixed"><parent link="l6"/><child link="tip_link"/>
<origin xyz="0 0 {l}"/></joint></robot>"""


def test_from_urdf_reproduces_the_default_segment(tmp_path):
    link = 1 / 6
    joints = []
    for k in range(6):
        axis = "1 0 0" if k % 2 == 0 else "0 1 0"
        z = 0 if k == 0 else link
        joints.append(f'<link name="l{k + 1}"/><joint name="j{k}" type="revolute"><parent link="l{k}"/>'
                      f'<child link="l{k + 1}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>'
                      f'<limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="10" velocity="5"/>'
                      f'</joint>')
    path = tmp_path / "segment.urdf"
    path.write_text(SEGMENT_URDF.format(joints="\n".join(joints), l=link))
    spec = ArmSpec.from_urdf(path, tip_frame="tip_link", num_segments=3)
    q = np.random.default_rng(2).uniform(spec.lower, spec.upper)
    np.testing.assert_allclose(ArmKinematics(spec).tip_positions(q), analytic_tips(q, 3), atol=1e-9)
    with pytest.raises(ValueError, match="tip_frame"):
        ArmSpec.from_urdf(path, tip_frame="nope")
    with pytest.raises(ValueError, match="no URDF"):
        ArmSpec.from_urdf(tmp_path / "missing.urdf", tip_frame="tip_link")


@pytest.mark.parametrize("n", [1, 4, 7])
def test_single_arm_fk_reads_pinocchio_in_place(n):
    """The single env's FK is a view of Pinocchio's frame placements: it must be in use and equal to a copy."""
    from segmented_arm_env.engine.backends import PinocchioFK

    spec = ArmSpec(num_segments=n)
    fk, reference = PinocchioFK(spec), ArmKinematics(spec)
    for fk_ in (fk, pickle.loads(pickle.dumps(fk))):
        assert fk_._live is not None, "the zero-copy layout check failed: the fast path is off"
        for q in np.random.default_rng(n).uniform(spec.lower, spec.upper, (5, 6 * n)):
            chain, local = fk_.frames_and_local(q[None])
            assert local is None and chain.shape == (1, n + 1, 3, 4) and not chain.flags.writeable
            np.testing.assert_array_equal(chain[0, 0], np.eye(4)[:3])
            np.testing.assert_array_equal(chain[0, 1:], reference.tip_frames(q)[:, :3])
