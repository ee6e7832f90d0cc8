"""The Franka Kitchen world (gymnasium-robotics `FrankaKitchen-v1` on MuJoCo) driven the way a real arm
is: joint position targets for the 7 arm joints plus a gripper width, tracked by the model's own
position actuators, stepped in control ticks. Resets are randomised (arm pose and object noise), task
completion uses the environment's own goals and threshold, and the camera renders with shadows and
reflections off (measured ~10x cheaper, same geometry and colours) into an offscreen buffer of the
image's own size."""

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import gymnasium as gym  # noqa: E402
import gymnasium_robotics  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import BONUS_THRESH, OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES  # noqa: E402

gym.register_envs(gymnasium_robotics)

TASKS = ["microwave", "kettle", "light switch", "slide cabinet", "hinge cabinet", "bottom burner", "top burner"]
ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
PHYSICS_DT = 0.002
TICK_S = 0.02  # control tick: joint states and commands at 50 Hz
# Panda joint position limits (rad, Franka's published Panda limits): the policy node's preset and the sim enforce them,
# so the experts stay within them too (the kitchen model's own ranges are wider on some joints).
PANDA_POS = np.array(
    [(-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698), (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973)]
)
# Multisample anti-aliasing of the policy's camera. The environment asks for 8 samples; with OSMesa that
# costs ~3x the frame (87 ms against 29 ms for 32x32 here, measured while 2 generator workers ran), and
# rendering bounds both play generation and the simulator's speed. Play and the sim that evaluates a
# policy must render alike: generated play records its value in `world.json`; the bundled play
# (tests/data/kitchen_play) is 8, everything newer 0.
DEFAULT_MSAA = 0
CAMERA = {"distance": 2.2, "azimuth": 70.0, "elevation": -35.0, "lookat": np.array([-0.2, 0.5, 2.0])}
# The video camera (demos, README): wider than the policy's camera, never the policy's input.
VIDEO_CAMERA = {"distance": 2.6, "azimuth": 60.0, "elevation": -30.0, "lookat": np.array([-0.2, 0.45, 2.0])}


def _free_camera(spec):
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = spec["distance"], spec["azimuth"], spec["elevation"]
    cam.lookat[:] = spec["lookat"]
    return cam


class KitchenWorld:
    def __init__(self, image_size=96, render=True, video_size=None, msaa=DEFAULT_MSAA):
        self.env = gym.make("FrankaKitchen-v1", tasks_to_complete=TASKS)
        self.u = self.env.unwrapped
        self.model, self.data = self.u.model, self.u.data
        # The bodies link_heights reads every sim tick: the base, the elbow, link 7.
        names = ("panda0_link0", "panda0_link4", "panda0_link7")
        self._audit_ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
        self.ticks_per_step = int(round(TICK_S / self.model.opt.timestep))
        r = self.model.jnt_range[:7]
        self.arm_q_limits = np.stack([np.maximum(r[:, 0], PANDA_POS[:, 0]), np.minimum(r[:, 1], PANDA_POS[:, 1])], 1)
        # An offscreen buffer of the image's size (the model asks for 2560x1920): the same pixels, ~20 % faster.
        self.model.vis.quality.offsamples = msaa
        side = max(image_size, video_size or 0)
        self.model.vis.global_.offwidth, self.model.vis.global_.offheight = side, side
        self.renderer = mujoco.Renderer(self.model, image_size, image_size) if render else None
        self.camera = _free_camera(CAMERA)
        self.video_renderer = mujoco.Renderer(self.model, video_size, video_size) if video_size else None
        self.video_camera = _free_camera(VIDEO_CAMERA)
        self.time_s = 0.0
        self.done = set()

    def reset(self, rng, arm_noise=0.05, object_noise=0.005):
        """Home pose plus uniform noise on the arm (rad) and on every object joint (rad or m)."""
        self.env.reset(seed=int(rng.integers(2**31)))
        qpos = self.u.robot_env.init_qpos.copy()
        qpos[:7] += rng.uniform(-arm_noise, arm_noise, 7)
        # The environment's home has joint 2 at -1.768, just past the Panda's -1.7628: start inside.
        qpos[:7] = np.clip(qpos[:7], PANDA_POS[:, 0] + 0.01, PANDA_POS[:, 1] - 0.01)
        qpos[9:23] += rng.uniform(-object_noise, object_noise, 14)
        qpos[23:26] += rng.uniform(-object_noise, object_noise, 3)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0
        self.data.ctrl[:7] = qpos[:7]
        self.data.ctrl[7:9] = qpos[7:9]
        mujoco.mj_forward(self.model, self.data)
        self.time_s = 0.0
        self.done = set(self.completed())
        return self.done

    def arm_q(self):
        return self.data.qpos[:7].copy()

    def gripper_width(self):
        return float(self.data.qpos[7] + self.data.qpos[8])

    def link_heights(self):
        """The lowest of the elbow (link 4's origin), the flange (0.107 m along link 7's axis) and the TCP
        (0.2104 m along it), in the arm's base frame (its z up), from MuJoCo's body poses, m."""
        d, ids = self.data, self._audit_ids
        r0, p0 = d.xmat[ids[0]].reshape(3, 3), d.xpos[ids[0]]
        r7, p7 = d.xmat[ids[2]].reshape(3, 3), d.xpos[ids[2]]
        points = [d.xpos[ids[1]], p7 + r7[:, 2] * 0.107, p7 + r7[:, 2] * 0.2104]
        return float(min((r0.T @ (p - p0))[2] for p in points))

    def command(self, arm_q, width):
        """Sets the position targets: arm joints (rad) clipped to their range, gripper width (m) 0..0.08."""
        self.data.ctrl[:7] = np.clip(arm_q, self.arm_q_limits[:, 0], self.arm_q_limits[:, 1])
        self.data.ctrl[7:9] = np.clip(width, 0.0, 0.08) / 2

    def tick(self):
        """Advances one control tick; returns the tasks completed during it."""
        mujoco.mj_step(self.model, self.data, nstep=self.ticks_per_step)
        self.time_s += TICK_S
        now = set(self.completed())
        new = [t for t in TASKS if t in now and t not in self.done]
        self.done |= now
        return new

    def completed(self):
        q = self.data.qpos
        return [t for t in TASKS if np.linalg.norm(q[OBS_ELEMENT_INDICES[t]] - OBS_ELEMENT_GOALS[t]) < BONUS_THRESH]

    def image(self):
        return self._render(self.renderer, self.camera)

    def video_frame(self):
        """A frame of the video camera (world built with video_size)."""
        return self._render(self.video_renderer, self.video_camera)

    def _render(self, renderer, camera):
        renderer.update_scene(self.data, camera)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return renderer.render()

    def site(self, name):
        return self.data.site(name).xpos.copy()

    def close(self):
        for r in (self.renderer, self.video_renderer):
            if r is not None:
                r.close()
        self.env.close()
