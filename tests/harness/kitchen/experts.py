"""Scripted experts for the seven Franka Kitchen tasks, built on MuJoCo's kinematics: Cartesian
waypoints for the hand (approach, grasp or contact, the task's motion along the object's own joint
axis, retreat), turned into joint position targets by Jacobian IK at every control tick. Each expert is a
generator `expert(world, hand, style)` of (arm joint targets, gripper width) per tick, moving a `Hand`
that starts from the current command, and reads the world as it goes, so it adapts
to where the reset put things. A `style` draws the play-like variation: approach offsets, speeds and
pauses (several distinct ways to do each task)."""

import numpy as np

from .ik import Ik
from .world import TICK_S

OPEN, CLOSED = 0.08, 0.0


def _min_jerk(n):
    s = np.linspace(0.0, 1.0, max(2, n))[1:]
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _rot_axis(axis, a):
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def _interpolate(ra, rb, f):
    """Rotation a fraction f of the way from ra to rb (about their relative rotation's axis)."""
    rel = ra.T @ rb
    angle = np.arccos(np.clip((np.trace(rel) - 1) / 2, -1.0, 1.0))
    if angle < 1e-6:
        return rb
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / (2 * np.sin(angle))
    return ra @ _rot_axis(axis, f * angle)


class Hand:
    """Moves the end effector along Cartesian paths, yielding joint targets per control tick."""

    def __init__(self, world, q=None, width=None):
        """Starts from the commanded targets `q` and `width` (default: the measured ones)."""
        self.world, self.ik = world, Ik(world.model, world.arm_q_limits)
        self.q = world.arm_q() if q is None else np.array(q, float)
        self.width = world.gripper_width() if width is None else float(width)
        self.pos, self.rot = self.ik.pose(world.data, self.q)
        self.home_rot = self.rot.copy()

    def path(self, points, rots, width=None, duration_s=1.0):
        """Follows `points` (and orientations) with a min-jerk time law over `duration_s`."""
        points, rots = [self.pos] + list(points), [self.rot] + list(rots)
        seg = np.cumsum([0] + [np.linalg.norm(b - a) + 1e-6 for a, b in zip(points[:-1], points[1:])])
        w0 = self.width
        w1 = w0 if width is None else width
        for s in _min_jerk(int(duration_s / TICK_S)):
            d = s * seg[-1]
            i = min(int(np.searchsorted(seg, d, side="right")) - 1, len(points) - 2)
            f = (d - seg[i]) / (seg[i + 1] - seg[i])
            pos = points[i] + f * (points[i + 1] - points[i])
            rot = _interpolate(rots[i], rots[i + 1], f)
            self.q, _ = self.ik.solve(self.world.data, pos, rot, q0=self.q, iters=20)
            self.width = w0 + s * (w1 - w0)
            yield self.q.copy(), self.width
        self.pos, self.rot = points[-1], rots[-1]

    def to(self, pos, rot=None, width=None, duration_s=1.0):
        yield from self.path([np.asarray(pos, float)], [self.rot if rot is None else rot], width, duration_s)

    def grip(self, width, duration_s=0.4):
        yield from self.path([self.pos], [self.rot], width, duration_s)

    def wait(self, duration_s):
        yield from self.path([self.pos], [self.rot], None, duration_s)


def _joint_frame(world, joint):
    j = world.data.joint(joint)
    return j.xanchor.copy(), j.xaxis.copy(), float(world.data.qpos[world.model.joint(joint).qposadr[0]])


def _arc(world, hand, site, joint, target_angle, n=8, grasp_offset=None):
    """Hand poses that carry `site` around `joint` from its angle now to `target_angle`."""
    anchor, axis, angle = _joint_frame(world, joint)
    p0 = world.site(site) + (np.zeros(3) if grasp_offset is None else grasp_offset)
    points, rots = [], []
    for k in range(1, n + 1):
        a = (target_angle - angle) * k / n
        r = _rot_axis(axis, a)
        points.append(anchor + r @ (p0 - anchor))
        rots.append(r @ hand.rot)
    return points, rots


MICRO_PITCH = -0.4


def microwave(world, hand, style):
    """The handle is low: the hand points a little downwards, or the wrist (joint 6) would pass its limit."""
    handle = world.site("microhandle_site")
    pitched = _rot_axis(np.array([1.0, 0.0, 0.0]), MICRO_PITCH) @ hand.home_rot
    back = np.array([0.0, -0.12, 0.0])
    yield from hand.to(handle + back + style.offset(0.03), pitched, width=OPEN, duration_s=style.speed(1.6))
    yield from hand.to(handle + np.array([0.0, 0.0, 0.0]), duration_s=style.slow(1.0))
    yield from hand.grip(CLOSED, duration_s=0.6)
    points, rots = _arc(world, hand, "microhandle_site", "microwave", -1.2, n=12)
    yield from hand.path(points, rots, duration_s=style.slow(5.0))
    yield from hand.grip(OPEN)
    yield from hand.to(hand.pos + np.array([0.08, -0.1, 0.0]), duration_s=style.speed(0.8))


def slide_cabinet(world, hand, style):
    handle = world.site("slide_site")
    yield from hand.to(handle + np.array([0.0, -0.14, 0.0]) + style.offset(0.03), width=OPEN, duration_s=style.speed(1.8))
    yield from hand.to(handle + np.array([0.0, 0.0, 0.0]), duration_s=style.slow(1.0))
    yield from hand.grip(CLOSED, duration_s=0.6)
    yield from hand.to(hand.pos + np.array([0.42, 0.0, 0.0]), duration_s=style.slow(3.5))
    yield from hand.grip(OPEN)
    yield from hand.to(hand.pos + np.array([0.0, -0.12, 0.0]), duration_s=style.speed(0.8))


def hinge_cabinet(world, hand, style):
    low = np.array([0.0, 0.0, -0.13])  # the handle's lower end: the top is beyond the arm's reach
    handle = world.site("hinge_site2") + low
    yield from hand.to(handle + np.array([0.0, -0.14, 0.0]) + style.offset(0.02), width=OPEN, duration_s=style.speed(2.2))
    yield from hand.to(handle + np.array([0.0, -0.01, 0.0]), duration_s=style.speed(1.0))
    yield from hand.grip(CLOSED, duration_s=0.6)
    points, _ = _arc(world, hand, "hinge_site2", "right_hinge_cabinet", 1.35, n=12, grasp_offset=low)
    # The handle is a vertical bar the fingers turn about, so the hand keeps its orientation (turning
    # with the door runs the wrist into its limits).
    yield from hand.path(points, [hand.rot] * len(points), duration_s=style.slow(4.5))
    yield from hand.grip(OPEN)
    yield from hand.to(hand.pos + np.array([0.0, -0.1, 0.0]), duration_s=style.speed(0.8))


LEVER_DZ = -0.02


def light_switch(world, hand, style):
    """The lever is caught between the open fingers, turned to lie one above the other, and carried."""
    lever = world.site("light_site")
    fork = _rot_axis(hand.rot[:, 2], -np.pi / 2) @ hand.rot
    yield from hand.to(lever + np.array([0.07, -0.12, LEVER_DZ]) + style.offset(0.02), fork, width=OPEN, duration_s=style.speed(1.8))
    yield from hand.to(lever + np.array([0.05, 0.015, LEVER_DZ]), duration_s=style.slow(1.0))
    yield from hand.wait(0.3)
    yield from hand.to(lever + np.array([-0.15, 0.015, LEVER_DZ]), duration_s=style.slow(2.0))
    yield from hand.to(hand.pos + np.array([0.0, -0.12, 0.0]), duration_s=style.speed(0.8))


def _knob(site):
    def expert(world, hand, style):
        knob = world.site(site)
        yield from hand.to(knob + np.array([0.0, -0.14, 0.0]) + style.offset(0.02), width=OPEN, duration_s=style.speed(1.8))
        yield from hand.to(knob + np.array([0.0, -0.02, 0.0]), duration_s=style.speed(0.8))
        yield from hand.grip(CLOSED)
        start = hand.q.copy()
        for s in _min_jerk(int(style.slow(1.5) / TICK_S)):
            q = start.copy()
            q[6] += 1.2 * s
            hand.q = q
            yield q, hand.width
        yield from hand.grip(OPEN)
        hand.pos, hand.rot = hand.ik.pose(world.data, hand.q)
        yield from hand.to(hand.pos + np.array([0.0, -0.12, 0.0]), duration_s=style.speed(0.8))

    return expert


def kettle(world, hand, style):
    body = world.data.body("kettle").xpos.copy()
    start = np.array([body[0], body[1] - 0.22, 1.70])
    yield from hand.to(start + np.array([0.0, -0.05, 0.08]) + style.offset(0.02), width=CLOSED, duration_s=style.speed(1.8))
    yield from hand.to(start, duration_s=style.speed(0.8))
    yield from hand.to(np.array([body[0] + 0.03, body[1] + 0.20, 1.70]), duration_s=style.slow(3.0))
    yield from hand.to(hand.pos + np.array([0.0, -0.15, 0.05]), duration_s=style.speed(0.8))


class Style:
    """Play-like variation of one attempt."""

    def __init__(self, rng, variation=1.0):
        self.rng, self.variation = rng, variation

    def offset(self, scale):
        return self.rng.uniform(-scale, scale, 3) * self.variation

    def speed(self, duration_s):
        """Free motion: 20 % faster to 35 % slower."""
        return duration_s * (1.0 + self.variation * self.rng.uniform(-0.2, 0.35))

    def slow(self, duration_s):
        """Contact motion: never faster than the nominal, up to 40 % slower."""
        return duration_s * (1.0 + self.variation * self.rng.uniform(0.0, 0.4))


EXPERTS = {
    "microwave": microwave,
    "kettle": kettle,
    "light switch": light_switch,
    "slide cabinet": slide_cabinet,
    "hinge cabinet": hinge_cabinet,
    "bottom burner": _knob("knob2_site"),
    "top burner": _knob("knob4_site"),
}
