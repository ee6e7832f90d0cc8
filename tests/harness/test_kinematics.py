"""The node's forward kinematics (src/control/kinematics.rs, `playfusion kinematics`) against two
independent implementations, at 10 000 random joint configurations within the Panda's limits:

- MuJoCo's own URDF reader on config/robots/panda_kinematics.urdf (the real arm's chain): every link;
- MuJoCo's body poses in the Franka Kitchen simulation's MJCF (gymnasium-robotics) against
  config/robots/kitchen_panda_kinematics.urdf, the chain the kitchen node config uses; and how the sim's
  arm differs from the real one's description (joints 6 and 7).
"""

import json
import pathlib
import re

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
ROBOTS = ROOT / "config" / "robots"
LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
N = 10_000


def configurations(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(LOWER, UPPER, size=(N, 7))


def node_poses(run, tmp_path, urdf: pathlib.Path, q: np.ndarray) -> tuple[list[str], np.ndarray]:
    f = tmp_path / "q.json"
    f.write_text(json.dumps(q.tolist()))
    p = run("kinematics", "--urdf", str(urdf), "--configurations", str(f))
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    return out["links"], np.array(out["poses"])  # [N, links, 7]: xyz, wxyz


def angle(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Angle of the rotation between unit quaternions (w, x, y, z), rad."""
    dot = np.abs(np.sum(qa * qb, axis=-1)).clip(0, 1)
    return 2 * np.arccos(dot)


def mujoco_from_urdf(urdf: pathlib.Path):
    import mujoco

    xml = urdf.read_text()
    # MuJoCo needs a mass on moving bodies and keeps fixed links only when told; kinematics are unchanged.
    inertial = '<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
    xml = re.sub(r'<link name="([^"]+)"/>', lambda m: f'<link name="{m.group(1)}">{inertial}</link>', xml)
    xml = re.sub(r"(<robot [^>]*>)", r'\1<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>', xml, count=1)
    return mujoco.MjModel.from_xml_string(xml)


def test_the_nodes_kinematics_match_mujocos_reading_of_the_urdf(run, tmp_path):
    import mujoco

    urdf = ROBOTS / "panda_kinematics.urdf"
    q = configurations(0)
    links, ours = node_poses(run, tmp_path, urdf, q)
    m = mujoco_from_urdf(urdf)
    d = mujoco.MjData(m)
    ids = [m.body(name).id for name in links]
    theirs = np.zeros_like(ours)
    for k in range(N):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(m, d)
        theirs[k, :, :3] = d.xpos[ids]
        theirs[k, :, 3:] = d.xquat[ids]
    dp = np.abs(ours[..., :3] - theirs[..., :3]).max()
    da = angle(ours[..., 3:], theirs[..., 3:]).max()
    print(f"{N} configurations, {len(links)} links: position {dp:.1e} m, rotation {da:.1e} rad at most")
    assert dp < 1e-6 and da < 1e-6


@pytest.fixture(scope="module")
def kitchen():
    import sys

    sys.path.insert(0, str(ROOT / "tests" / "harness"))
    from kitchen.world import KitchenWorld

    return KitchenWorld(image_size=32, render=False)


def kitchen_poses(world, q: np.ndarray, bodies: list[str]) -> np.ndarray:
    """Body poses in the kitchen arm's base frame (panda0_link0), [N, bodies, 7]."""
    import mujoco

    m, d = world.model, world.data
    base = m.body("panda0_link0").id
    ids = [m.body(b).id for b in bodies]
    out = np.zeros((len(q), len(ids), 7))
    for k in range(len(q)):
        d.qpos[:7] = q[k]
        mujoco.mj_kinematics(m, d)
        r0 = d.xmat[base].reshape(3, 3)
        for i, b in enumerate(ids):
            out[k, i, :3] = r0.T @ (d.xpos[b] - d.xpos[base])
            rel = np.zeros(4)
            q0 = np.zeros(4)
            mujoco.mju_negQuat(q0, d.xquat[base])
            mujoco.mju_mulQuat(rel, q0, d.xquat[b])
            out[k, i, 3:] = rel
    return out


def test_the_kitchen_chain_matches_the_simulators_arm_and_says_how_it_differs_from_the_real_one(run, tmp_path, kitchen):
    q = configurations(1)
    links, ours = node_poses(run, tmp_path, ROBOTS / "kitchen_panda_kinematics.urdf", q)
    names = [f"panda_link{i}" for i in range(1, 8)]
    theirs = kitchen_poses(kitchen, q, [f"panda0_link{i}" for i in range(1, 8)])
    sel = ours[:, [links.index(n) for n in names]]
    dp = np.abs(sel[..., :3] - theirs[..., :3]).max()
    da = angle(sel[..., 3:], theirs[..., 3:]).max()
    print(f"kitchen MJCF vs its chain, {N} configurations, links 1-7: position {dp:.1e} m, rotation {da:.1e} rad at most")
    assert dp < 1e-6 and da < 1e-6
    # The real arm's chain agrees with the sim's on links 1-5 exactly; for links 6 and 7 only with the
    # sim's joint 6 read as pi/2 and its joint 7 as pi/4 more, and then to the MJCF's rounding.
    links_real, real = node_poses(run, tmp_path, ROBOTS / "panda_kinematics.urdf", q[:1000] + [0, 0, 0, 0, 0, np.pi / 2, np.pi / 4])
    real = real[:, [links_real.index(n) for n in names]]
    sim = theirs[:1000]
    assert np.abs(real[:, :5, :3] - sim[:, :5, :3]).max() < 1e-9
    dp67 = np.abs(real[:, 5:, :3] - sim[:, 5:, :3]).max()
    da67 = angle(real[:, 5:, 3:], sim[:, 5:, 3:]).max()
    print(f"real chain at (q6 + pi/2, q7 + pi/4) vs the sim, links 6-7: position {dp67:.1e} m, rotation {da67:.1e} rad")
    assert dp67 < 1e-3 and 1e-4 < da67 < 3e-3, "the MJCF's rounded quaternions tilt link 6 by about 1e-3 rad"


def test_bad_kinematics_inputs_are_refused_with_what_to_fix(run, tmp_path):
    f = tmp_path / "short.json"
    f.write_text("[[0, 0, 0]]")
    p = run("kinematics", "--configurations", str(f))
    assert p.returncode != 0 and "3 joint positions" in p.stderr and "7 movable joints" in p.stderr, p.stderr
    p = run("kinematics", "--tip", "hand")
    assert p.returncode != 0 and "no link 'hand'" in p.stderr, p.stderr
