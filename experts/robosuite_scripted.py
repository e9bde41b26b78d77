"""Scripted waypoint experts for the robosuite suite, acting on the simulator state.

Each task is a short list of phases (approach, grasp, lift, carry, place, release; for Door: reach
the handle, press it down, pull the door open). A phase drives the end effector to a waypoint with a
proportional command in the OSC_POSE controller's normalised deltas (1 = 5 cm / 0.5 rad per step), with
the gripper pointing down and turned to the object's yaw, and ends when the waypoint is reached or its
step budget runs out. Collection keeps only the episodes that succeed, as for Meta-World.

Scalar trigonometry and norms go through `math`, not numpy: numpy's AVX-512 kernels round some
results differently from its AVX2 ones, and an expert's last-bit difference grows into other demos
on another host (Door's diverged within three episodes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.errors import HarnessError
from harness.suites.robosuite import import_robosuite, state_view

# OSC_POSE's output limits: a normalised action of 1 asks for this much motion in one control step.
POSITION_SCALE_M = 0.05
ROTATION_SCALE_RAD = 0.5
OPEN, CLOSED = -1.0, 1.0
# PickPlaceCan's target: the centre of the can's quarter of bin 2 (robosuite's `target_bin_placements`
# for object 3; the bin's position and size are fixed in its arena).
CAN_TARGET_XY = np.array([0.1975, 0.4025])


def _quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw / math.hypot(*quat_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    """Axis times angle of a rotation matrix (angles below pi)."""
    trace = rotation[0, 0] + rotation[1, 1] + rotation[2, 2]
    angle = math.acos(min(max((trace - 1.0) / 2.0, -1.0), 1.0))
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    return axis / (2.0 * math.sin(angle)) * angle


def _yaw(rotation: np.ndarray) -> float:
    """Heading of a frame's x axis in the world's horizontal plane."""
    return math.atan2(rotation[1, 0], rotation[0, 0])


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(angle: float, period: float) -> float:
    """Angle into [-period/2, period/2)."""
    return (angle + period / 2) % period - period / 2


@dataclass
class Phase:
    name: str
    max_steps: int
    gripper: float
    tolerance_m: float | None = None  # ends when the end effector is this close to the waypoint
    # Phases without a tolerance (grasp, release) run exactly max_steps.


class RobosuiteScriptedExpert:
    """A waypoint script per task (lift, stack, pick-place-can, door)."""

    suites = ("robosuite",)
    kind = "scripted"

    def __init__(self, task: str):
        import_robosuite()  # one clear error for a missing simulator or a broken GL backend
        if task not in SCRIPTS:
            raise HarnessError(f"no scripted robosuite expert for {task!r}; known: {', '.join(SCRIPTS)}")
        self.task = task
        self._phases, self._waypoint = SCRIPTS[task]
        self.reset()

    def reset(self, seed: int | None = None) -> None:  # seed: unused, the expert reacts to observations
        self._phase = 0
        self._steps_in_phase = 0
        self._memory: dict[str, np.ndarray | float] = {}

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        view = state_view(self.task, obs["state"])
        eef = view["robot0_eef_pos"]
        rotation = _quat_to_matrix(view["robot0_eef_quat"])
        memory = self._memory
        if "down" not in memory:  # the reset pose points the gripper down: keep that, turned in yaw
            memory["down"] = rotation
            memory["yaw"] = 0.0
        phase = self._phases[self._phase]
        target, yaw = self._waypoint(phase.name, view, memory)
        if yaw is not None:
            memory["yaw"] = yaw
        if (self._steps_in_phase >= phase.max_steps
                or (phase.tolerance_m is not None and math.hypot(*(target - eef)) < phase.tolerance_m)):
            if self._phase < len(self._phases) - 1:
                self._phase += 1
                self._steps_in_phase = 0
                phase = self._phases[self._phase]
                target, yaw = self._waypoint(phase.name, view, memory)
                if yaw is not None:
                    memory["yaw"] = yaw
        self._steps_in_phase += 1
        goal_rotation = _about_z(float(memory["yaw"])) @ memory["down"]
        action = np.zeros(7)
        action[:3] = 1.5 * (target - eef) / POSITION_SCALE_M
        action[3:6] = 1.5 * _rotation_vector(goal_rotation @ rotation.T) / ROTATION_SCALE_RAD
        action[6] = phase.gripper
        return np.clip(action, -1.0, 1.0).astype(np.float32)


def _grasp_yaw(view, memory, quat_key: str) -> float:
    """Yaw (relative to the reset pose) that lines the fingers up with a cube's faces (90-degree symmetry)."""
    if "grasp_yaw" not in memory:
        cube_yaw = _yaw(_quat_to_matrix(view[quat_key]))
        memory["grasp_yaw"] = _wrap(cube_yaw - _yaw(memory["down"]), np.pi / 2)
    return float(memory["grasp_yaw"])


PICK_PHASES = [
    Phase("above", 80, OPEN, 0.012),
    Phase("descend", 60, OPEN, 0.006),
    Phase("grasp", 12, CLOSED),
    Phase("lift", 60, CLOSED, 0.015),
    Phase("carry", 100, CLOSED, 0.012),
    Phase("lower", 60, CLOSED, 0.008),
    Phase("release", 10, OPEN),
    Phase("retreat", 100, OPEN, 0.01),
]


def _pick_and_place(object_key: str, quat_key: str | None, lift_z: float, place):
    """Waypoints of a pick-and-place: `place(view, memory)` is where the end effector lets go."""

    def waypoint(name, view, memory):
        obj = view[object_key]
        yaw = _grasp_yaw(view, memory, quat_key) if quat_key else None
        if name in ("above", "descend"):
            memory["grasp_xy"] = obj[:2].copy()
            return obj + np.array([0.0, 0.0, 0.1 if name == "above" else 0.0]), yaw
        if name == "grasp":
            memory["held_offset"] = view["robot0_eef_pos"] - obj
            return obj + np.array([0.0, 0.0, 0.0]), None
        if name == "lift":
            return np.array([*memory["grasp_xy"], lift_z]), None
        drop = place(view, memory)
        if name == "carry":
            return np.array([*drop[:2], lift_z]), None
        if name in ("lower", "release"):
            return drop, None
        return drop + np.array([0.0, 0.0, 0.12]), None

    return waypoint


def _stack_place(view, memory):
    # cubeA (half-size 2 cm) comes to rest on cubeB (half-size 2.5 cm), released 5 mm above contact.
    target_centre = view["cubeB_pos"] + np.array([0.0, 0.0, 0.025 + 0.02 + 0.005])
    return target_centre + memory["held_offset"]


def _can_place(view, memory):
    return np.array([*CAN_TARGET_XY, 1.0])


LIFT_PHASES = PICK_PHASES[:4]


# In the door's own frame (robosuite's door_lock.xml) the hinge is 0.255 m from the door body along its
# width axis u, and the handle site sits at -0.05 u - 0.10 n (latch plus site offsets; n, the
# door's outward normal, is u turned 90 degrees about z).
HINGE_OFFSET_M = 0.255
PULL_STEP_M = 0.03  # per step along the arc; a faster pull slid off the bar, a slower one let the lever turn back
HANDLE_IN_DOOR = np.array([[-0.05, 0.10], [-0.10, -0.05]])  # (handle - door) = HANDLE_IN_DOOR @ u, in xy


def _solve_2x2(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """x with matrix @ x = rhs, by Cramer's rule: np.linalg.solve goes through OpenBLAS, whose
    kernels (chosen for the CPU) round differently from host to host."""
    (a, b), (c, d) = matrix
    det = a * d - b * c
    return np.array([(d * rhs[0] - b * rhs[1]) / det, (a * rhs[1] - c * rhs[0]) / det])


def _hinge_xy(view, memory) -> np.ndarray:
    """Where the door turns, from the first frame's door and handle positions."""
    if "hinge_xy" not in memory:
        u = _solve_2x2(HANDLE_IN_DOOR, view["handle_pos"][:2] - view["door_pos"][:2])
        u /= math.hypot(*u)
        memory["hinge_xy"] = view["door_pos"][:2] + HINGE_OFFSET_M * u
        # Fingers across the bar: at the door's unrotated placement (u = -x) the reset yaw does it.
        memory["bar_yaw"] = _wrap(math.atan2(u[1], u[0]) - np.pi, np.pi)
    return memory["hinge_xy"]


def _door_waypoint(name, view, memory):
    # The handle is a lever pointing at the robot; the fingers close across its bar.
    handle, eef = view["handle_pos"], view["robot0_eef_pos"]
    hinge = _hinge_xy(view, memory)
    if name == "above":
        return handle + np.array([0.0, 0.0, 0.08]), memory["bar_yaw"]
    if name in ("descend", "grasp"):
        return handle, memory["bar_yaw"]
    if name == "press":  # turning the lever down swings the latch out of the frame
        return handle + np.array([0.0, 0.0, -0.06]), None
    # Pull along the door's arc about its hinge (the free edge swings towards the robot), leaning 1 cm
    # outwards: leaning inwards turns the lever, held down, back up and lets the latch catch.
    radial = eef[:2] - hinge
    radius = math.hypot(*radial)
    tangent = np.array([-radial[1], radial[0]]) / radius
    return eef + np.array([*(PULL_STEP_M * tangent + 0.01 * radial / radius), 0.0]), None


DOOR_PHASES = [
    Phase("above", 80, OPEN, 0.01),
    Phase("descend", 60, OPEN, 0.006),
    Phase("grasp", 12, CLOSED),
    Phase("press", 40, CLOSED),
    Phase("pull", 250, CLOSED),
]

SCRIPTS = {
    "lift": (LIFT_PHASES, _pick_and_place("cube_pos", "cube_quat", 1.0, lambda view, memory: view["cube_pos"])),
    "stack": (PICK_PHASES, _pick_and_place("cubeA_pos", "cubeA_quat", 0.95, _stack_place)),
    "pick-place-can": (PICK_PHASES, _pick_and_place("Can_pos", None, 1.05, _can_place)),
    "door": (DOOR_PHASES, _door_waypoint),
}
