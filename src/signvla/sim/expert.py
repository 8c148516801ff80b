"""A scripted expert for the tabletop suites: grasp, lift, carry, place, with OSC deltas.

It reads privileged simulator state (``<object>_pos`` / ``<object>_quat``, declared in
``metadata.privileged_keys``) and looks the instruction up in the task catalog to know what to
move where. It never looks at images, so environments skip rendering for it. It is the
demonstrator for ``signvla sim collect`` and the upper-bound row of evaluations.

The controller is a phase machine; each phase has a Cartesian target for the grip site, an
orientation target (gripper pointing down, fingers across the object's short side), a gripper
command and a step budget, so a stuck phase moves on instead of hanging the episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from signvla.policy.base import NOOP_ACTION, Observation, PolicyError, PolicyMetadata
from signvla.sim.objects import OBJECTS, ObjectSpec, get_object, object_key
from signvla.sim.predicates import quat_to_mat
from signvla.sim.suites import DIRECTIONS, MOVE_DISTANCE, Goal, SimTask, find_task, get_sim_task

TABLE_TOP_Z = 0.8  # keep in step with signvla.sim.tabletop.TABLE_TOP_Z (no robosuite import here)
# Grip-site orientation with the gripper pointing straight down, fingers closing along world y.
R_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
CLOSE_AXIS_LOCAL = 1  # grip-site axis the fingers close along (y)


@dataclass(frozen=True)
class ExpertConfig:
    """Gains, clearances and step budgets of the scripted expert."""

    pos_gain: float = 25.0  # action per metre of position error (1.0 = 5 cm OSC step)
    pos_ki: float = 3.0  # action per metre of summed position error (removes steady-state error)
    integral_limit: float = 0.1  # metres: clamp of the summed error
    # metres: an axis sums its error only while within this distance of its target (anti-windup:
    # a 10 cm descent at full speed would otherwise wind the sum to its clamp and press the
    # fingers past the grasp height, into the support, where they jam)
    integral_zone: float = 0.02
    rot_gain: float = 2.0  # action per radian of orientation error (1.0 = 0.5 rad)
    approach_height: float = 0.10  # metres above the grasp point before descending
    descend_step: float = 0.02  # metres: the descent's target leads the grip site by at most this
    min_grasp_height: float = 0.012  # lowest grip-site height above the table
    tall_grasp_depth: float = 0.035  # tall objects are grasped this far below their top
    clearance: float = 0.04  # carried object's bottom above the tallest other object
    place_drop: float = 0.015  # release with the object's bottom this far above its support
    close_steps: int = 12  # steps with the gripper closing before lifting
    open_steps: int = 10  # steps with the gripper opening before retreating
    pos_tol: float = 0.008  # metres: a reach phase is done within this distance
    align_tol: float = 0.006  # metres: descend only while the grip site is this close over the object
    max_retries: int = 3  # failed grasps (object not lifted) retried from the approach
    max_grasp_width: float = 0.07  # metres: widest side the open fingers (8 cm) close on
    hand_half_length: float = 0.11  # Panda hand footprint along the finger-closing axis
    hand_half_width: float = 0.035  # ... and across it
    hand_height: float = 0.04  # hand housing bottom above the grip site
    phase_budget: int = 60  # steps after which a reach phase gives up and moves on
    # Grasp yaws of boxes are wrapped into [yaw_window, yaw_window + pi) (the fingers are
    # symmetric). Box sides sit near 0 and +-pi/2 (+- the layout's yaw range), so the window's
    # edge at -pi/4 keeps every choice >= 15 degrees from it and the turn is a continuous
    # function of what the camera sees (a learner copying the expert must be able to tell the
    # turn from the picture; docs/local_vla.md tells how an edge at -pi/2 broke that).
    yaw_window: float = -np.pi / 4

    def __post_init__(self) -> None:
        for name in ("pos_gain", "rot_gain", "approach_height", "clearance", "pos_tol", "integral_zone",
                     "descend_step"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ExpertConfig.{name} must be positive, got {getattr(self, name)!r}")
        if not -np.pi <= self.yaw_window <= 0:
            raise ValueError(f"ExpertConfig.yaw_window must be in [-pi, 0] radians, got {self.yaw_window!r}")
        for name in ("close_steps", "open_steps", "phase_budget"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ExpertConfig.{name} must be >= 1, got {getattr(self, name)!r}")


def _quat_xyzw_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a robosuite (x, y, z, w) quaternion."""
    return quat_to_mat(np.roll(np.asarray(q, dtype=float), 1))


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _log_map(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix."""
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    if angle < 1e-6:
        return np.zeros(3)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.pi - angle < 1e-3:  # near pi: axis from the symmetric part
        axis = np.sqrt(np.clip((np.diag(r) + 1.0) / 2.0, 0.0, None))
        axis *= np.sign(v + 1e-12)
        return axis * angle
    return v / (2.0 * np.sin(angle)) * angle


def _wrap_grasp_yaw(a: float, start: float) -> float:
    """Fingers are symmetric: a grasp yaw and yaw + pi are the same grasp; pick the one in
    [start, start + pi)."""
    return float((a - start) % np.pi + start)


_BY_KEY = {object_key(n): n for n in OBJECTS}


def _neighbours(obs: Observation, held: str) -> list[tuple[ObjectSpec, np.ndarray]]:
    """Every other object the observation reports (``<object>_pos``): the scene, not the
    catalog, decides what is in the way (the app may switch instructions within a scene)."""
    out = []
    for key, value in obs.items():
        if key.endswith("_pos") and key[:-4] in _BY_KEY and _BY_KEY[key[:-4]] != held:
            out.append((get_object(_BY_KEY[key[:-4]]), np.asarray(value, dtype=float)))
    return out


def is_round(spec: ObjectSpec) -> bool:
    """Round objects have no preferred grasp yaw (every turn is the same grasp)."""
    return spec.geoms[0].kind in ("cylinder", "sphere")


class ScriptedPolicy:
    """Privileged-state expert for the ``object`` and ``goal`` tabletop suites."""

    PHASES = ("approach", "descend", "close", "lift", "carry", "lower", "open", "retreat", "reopen",
              "done")

    def __init__(self, config: ExpertConfig = ExpertConfig()) -> None:
        self.config = config
        self._task: SimTask | None = None
        self.reset()

    @property
    def metadata(self) -> PolicyMetadata:
        keys = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "<object>_pos", "<object>_quat")
        return PolicyMetadata(name="scripted", action_horizon=1, needs_images=False,
                              privileged_keys=keys, extra={"phases": list(self.PHASES)})

    def reset(self) -> None:
        self._instruction: str | None = None
        self._restart()

    def _restart(self) -> None:
        """Phase state back to the start (new episode, or a new instruction mid-episode)."""
        self.phase = "approach"
        self._phase_steps = 0
        self._yaw = 0.0
        self._grasp_offset = 0.0  # grip-site z minus object-centre z once lifted
        self._place_xy: np.ndarray | None = None
        self._hold_xy: np.ndarray | None = None
        self._lift_start: tuple[float, float] | None = None  # (eef z, object z) when closed
        self.retries = 0  # failed grasps so far this episode
        self._integral = np.zeros(3)  # summed position error of the current phase
        self._z_hist: list[float] = []  # grip-site heights while descending (stall detection)

    # -- helpers -------------------------------------------------------------------------
    def _bind(self, instruction: str) -> SimTask:
        if self._task is not None and self._instruction == instruction:
            return self._task
        spec = find_task(instruction)
        if spec is None:
            raise PolicyError(f"scripted expert knows no task with instruction {instruction!r}; "
                              "it only solves the tabletop suites' own instructions")
        self._task = get_sim_task(spec.suite, spec.task_id)
        if self._instruction is not None:  # a new command mid-episode: plan it from scratch
            self._restart()
        self._instruction = instruction
        return self._task

    @staticmethod
    def _pose(obs: Observation, name: str) -> tuple[np.ndarray, np.ndarray]:
        k = object_key(name)
        try:
            return np.asarray(obs[f"{k}_pos"], dtype=float), np.asarray(obs[f"{k}_quat"], dtype=float)
        except KeyError:
            raise PolicyError(f"scripted expert needs privileged key {k}_pos/{k}_quat in the "
                              "observation (SimConfig(privileged=True))") from None

    # -- the world's geometry (hooks: the real-LIBERO expert reads it from the model) ---------
    table_z = TABLE_TOP_Z  # height of the surface objects stand on

    @staticmethod
    def _spec(name: str) -> ObjectSpec:
        """Shape of object ``name`` (the catalog's)."""
        return get_object(name)

    def _neighbours(self, obs: Observation, held: str) -> list[tuple[ObjectSpec, np.ndarray]]:
        """Every other object in the scene, with its centre."""
        return _neighbours(obs, held)

    def _grasp_xy(self, opos: np.ndarray) -> np.ndarray:
        """Where the fingers close, in xy: over the object's centre."""
        return np.asarray(opos[:2], dtype=float)

    def _yaw_candidates(self, spec: ObjectSpec, quat: np.ndarray) -> list[float]:
        """Grip-site yaws that put the fingers across a side the gripper can span."""
        if is_round(spec):
            return [float(a) for a in np.linspace(-np.pi / 2, np.pi / 2, 12, endpoint=False)]
        r = _quat_xyzw_to_mat(quat)
        close = R_DOWN[:, CLOSE_AXIS_LOCAL]
        out = []
        for axis in (spec.grasp_axis, 1 - spec.grasp_axis):  # short side first
            if 2 * spec.half_size[axis] > self.config.max_grasp_width:
                continue
            d = r[:, axis]
            out.append(_wrap_grasp_yaw(np.arctan2(d[1], d[0]) - np.arctan2(close[1], close[0]),
                                       self.config.yaw_window))
        return out

    def _hand_clearance(self, yaw: float, obs: Observation, task: SimTask, held: ObjectSpec,
                        opos: np.ndarray) -> float:
        """Free space (metres) between the Panda hand's footprint at ``yaw`` over the object
        and the tallest neighbours: the hand is ~22 cm long along the finger-closing axis and
        sits a few cm above the fingertips, so a tall carton beside the target blocks it."""
        c = self.config
        close = (_rot_z(yaw) @ R_DOWN)[:, CLOSE_AXIS_LOCAL][:2]
        perp = np.array([-close[1], close[0]])
        hand_bottom = self._grasp_z(held, opos) + c.hand_height
        best = np.inf
        for spec, p in self._neighbours(obs, task.goal.object):
            if p[2] + spec.half_size[2] < hand_bottom:
                continue  # lower than the hand: only the fingers pass it
            rel = p[:2] - opos[:2]
            da = max(abs(float(rel @ close)) - c.hand_half_length, 0.0)
            dp = max(abs(float(rel @ perp)) - c.hand_half_width, 0.0)
            best = min(best, float(np.hypot(da, dp)) - spec.footprint_radius)
        return best

    def _grasp_yaw(self, spec: ObjectSpec, quat: np.ndarray, obs: Observation | None = None,
                   task: SimTask | None = None, opos: np.ndarray | None = None) -> float:
        """The candidate yaw with the most room for the hand (ties: the smallest turn); a
        retry skips the candidates that already failed."""
        cands = self._yaw_candidates(spec, quat)
        if not cands:
            cands = [0.0]
        if obs is None or task is None or opos is None:
            return cands[0]
        scored = []
        for i, yaw in enumerate(cands):
            room = min(self._hand_clearance(yaw, obs, task, spec, opos), 0.03)
            scored.append((-room, abs(yaw) if is_round(spec) else i, yaw))
        scored.sort()
        order = [y for _, _, y in scored]
        return order[self.retries % len(order)]

    def _approach_height(self, spec: ObjectSpec, pos: np.ndarray) -> float:
        """How far above the grasp point the descent starts."""
        return self.config.approach_height

    def _travel_z(self, eef: np.ndarray, target: np.ndarray) -> float:
        """Lowest grip-site height for the approach's way from ``eef`` to ``target`` (the
        tabletop has nothing taller on the way than the approach height already clears)."""
        return float(target[2])

    def _grasp_z(self, spec: ObjectSpec, pos: np.ndarray) -> float:
        c = self.config
        z = pos[2]
        if spec.half_size[2] > 0.04:
            z = pos[2] + spec.half_size[2] - c.tall_grasp_depth
        return max(z, self.table_z + c.min_grasp_height)

    def _carry_z(self, obs: Observation, task: SimTask, held: ObjectSpec) -> float:
        tops = [self.table_z]
        for spec, p in self._neighbours(obs, task.goal.object):
            tops.append(p[2] + spec.half_size[2])
        bottom = max(tops) + self.config.clearance
        return bottom + held.half_size[2] + self._grasp_offset

    def _place_target(self, obs: Observation, task: SimTask, held: ObjectSpec) -> tuple[np.ndarray, float]:
        """(xy, grip-site z) where the held object is released."""
        goal: Goal = task.goal
        c = self.config
        if goal.relation == "move":
            dx, dy = DIRECTIONS[str(goal.direction)]
            if self._place_xy is None:
                start, _ = self._pose(obs, goal.object)
                self._place_xy = start[:2] + MOVE_DISTANCE * np.array([dx, dy])
            support = self.table_z
            xy = self._place_xy
        else:
            tspec = self._spec(str(goal.target))
            tpos, _ = self._pose(obs, str(goal.target))
            xy = tpos[:2]
            if tspec.role == "container":
                floor_top = tpos[2] - tspec.half_size[2] + 0.01
                rim = tpos[2] + tspec.half_size[2]
                fits = min(tspec.interior) > held.grasp_half_width + 0.035
                support = floor_top if fits else rim
            else:
                support = tpos[2] + tspec.half_size[2]
        z = support + c.place_drop + held.half_size[2] + self._grasp_offset
        return np.asarray(xy, dtype=float), float(z)

    def _next(self, phase: str) -> None:
        self.phase = phase
        self._phase_steps = 0
        self._integral = np.zeros(3)
        self._z_hist: list[float] = []
        self._going_down = False

    # -- Policy protocol -------------------------------------------------------------------
    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        task = self._bind(instruction)
        c = self.config
        try:
            eef = np.asarray(obs["robot0_eef_pos"], dtype=float)
            r_cur = _quat_xyzw_to_mat(obs["robot0_eef_quat"])
        except KeyError as exc:
            raise PolicyError(f"scripted expert needs observation key {exc}") from None
        held = self._spec(task.goal.object)
        opos, oquat = self._pose(obs, task.goal.object)
        self._phase_steps += 1
        gripper = -1.0
        target = eef.copy()

        if self.phase == "approach":
            if self._phase_steps == 1:  # choose once per approach (a retry may choose again)
                self._yaw = self._grasp_yaw(held, oquat, obs, task, opos)
            gxy = self._grasp_xy(opos)
            target = np.array([gxy[0], gxy[1], self._grasp_z(held, opos) + self._approach_height(held, opos)])
            if self._phase_steps < 3:  # first rise, then travel: never sweep low over the table
                target[2] = max(target[2], eef[2])
            target[2] = max(target[2], self._travel_z(eef, target))
            xy_err = np.linalg.norm(target[:2] - eef[:2])
            if xy_err < c.align_tol and self._reached(eef, target, r_cur, tol=3 * c.pos_tol):
                self._next("descend")
        elif self.phase == "descend":
            grasp_z = self._grasp_z(held, opos)
            gxy = self._grasp_xy(opos)
            xy_err = np.linalg.norm(gxy - eef[:2])
            # go down only while centred over the object (hysteresis: start within align_tol,
            # stop past twice that), otherwise re-centre at this height; at most descend_step a
            # step: a full-speed drop swings the hand sideways on a stretched-out arm
            if xy_err < c.align_tol:
                self._going_down = True
            elif xy_err > 2 * c.align_tol:
                self._going_down = False
            if self._going_down:
                target = np.array([gxy[0], gxy[1], max(grasp_z, eef[2] - c.descend_step)])
                self._z_hist.append(float(eef[2]))
            else:  # holding height to re-centre: not a stall
                target = np.array([gxy[0], gxy[1], eef[2]])
                self._z_hist.clear()
            stalled = len(self._z_hist) > 6 and abs(self._z_hist[-6] - eef[2]) < 0.001
            low_enough = eef[2] < grasp_z + 0.025
            if (self._reached(eef, target, r_cur, tol=c.pos_tol / 2) and abs(eef[2] - grasp_z) < c.pos_tol) \
                    or (stalled and low_enough and self._going_down) \
                    or self._phase_steps > c.phase_budget:
                self._hold_xy = self._grasp_xy(opos).copy()
                self._next("close")
            elif stalled and not low_enough and self._going_down:
                self._retry()  # blocked high on the way down (landed on the object): start over
        elif self.phase == "close":
            hold = self._hold_xy if self._hold_xy is not None else self._grasp_xy(opos)
            target = np.array([hold[0], hold[1], self._grasp_z(held, opos)])
            gripper = 1.0
            if self._phase_steps >= c.close_steps:
                self._grasp_offset = float(eef[2] - opos[2])
                self._lift_start = (float(eef[2]), float(opos[2]))
                self._next("lift")
        elif self.phase == "lift":
            gripper = 1.0
            target = np.array([eef[0], eef[1], self._carry_z(obs, task, held)])
            if self._dropped(eef, opos):
                self._retry()
            elif abs(target[2] - eef[2]) < 2 * c.pos_tol or self._phase_steps > c.phase_budget:
                self._next("carry")
        elif self.phase == "carry":
            gripper = 1.0
            xy, _ = self._place_target(obs, task, held)
            target = np.array([xy[0], xy[1], self._carry_z(obs, task, held)])
            if self._dropped(eef, opos):
                self._retry()
            elif np.linalg.norm(target[:2] - eef[:2]) < c.pos_tol or self._phase_steps > 2 * c.phase_budget:
                self._next("lower")
        elif self.phase == "lower":
            gripper = 1.0
            xy, z = self._place_target(obs, task, held)
            target = np.array([xy[0], xy[1], z])
            self._z_hist.append(float(eef[2]))
            # set down early: the object's bottom on its support stops the hand a little short
            # of the target, and friction then holds the last millimetres of xy error
            resting = len(self._z_hist) > 6 and abs(self._z_hist[-6] - eef[2]) < 0.001 \
                and eef[2] - z < 0.02 and np.linalg.norm(target[:2] - eef[:2]) < 0.02
            if resting or self._reached(eef, target, r_cur, tol=c.pos_tol):
                self._next("open")
        elif self.phase == "open":
            xy, z = self._place_target(obs, task, held)
            target = np.array([eef[0], eef[1], z])
            if self._phase_steps >= c.open_steps:
                self._next("retreat")
        elif self.phase == "retreat":
            target = np.array([eef[0], eef[1], eef[2] + 0.05])
            if self._phase_steps >= 15:
                self._next("done")
        elif self.phase == "reopen":  # a failed grasp: open and rise, then approach again
            target = np.array([eef[0], eef[1], eef[2] + 0.03])
            if self._phase_steps >= c.open_steps:
                self._next("approach")
        else:  # done: hold still, gripper open
            return NOOP_ACTION[None].copy()

        return self._action(target, eef, r_cur, gripper)

    def _action(self, target: np.ndarray, eef: np.ndarray, r_cur: np.ndarray,
                gripper: float) -> np.ndarray:
        """The (1, 7) OSC action that moves the grip site to ``target`` at ``_hand_rotation()``."""
        c = self.config
        rot_err = _log_map(self._hand_rotation() @ r_cur.T)
        action = np.zeros(7, dtype=np.float32)
        err = target - eef
        # integral term: OSC's impedance leaves a few-mm steady-state error on small deltas
        near = np.abs(err) < c.integral_zone
        self._integral = np.where(near, np.clip(self._integral + err, -c.integral_limit, c.integral_limit), 0.0)
        action[:3] = np.clip(c.pos_gain * err + c.pos_ki * self._integral, -1.0, 1.0)
        action[3:6] = np.clip(c.rot_gain * rot_err, -1.0, 1.0)
        action[6] = gripper
        return action[None]

    def _dropped(self, eef: np.ndarray, opos: np.ndarray) -> bool:
        """The object is not coming along: the gripper rose but the object stayed behind."""
        if self._lift_start is None:
            return False
        eef0, obj0 = self._lift_start
        rose = eef[2] - eef0
        return bool(rose > 0.04 and (opos[2] - obj0) < 0.5 * rose)

    def _retry(self) -> None:
        self.retries += 1
        self._lift_start = None
        self._next("reopen" if self.retries <= self.config.max_retries else "done")

    def _hand_rotation(self) -> np.ndarray:
        """The grip site's target orientation: pointing down, turned by the grasp yaw."""
        return _rot_z(self._yaw) @ R_DOWN

    def _reached(self, eef: np.ndarray, target: np.ndarray, r_cur: np.ndarray, tol: float) -> bool:
        if self._phase_steps > self.config.phase_budget:
            return True
        rot_ok = np.linalg.norm(_log_map(self._hand_rotation() @ r_cur.T)) < 0.08
        return bool(np.linalg.norm(target - eef) < tol and rot_ok)

    def debug_state(self) -> dict[str, Any]:
        return {"phase": self.phase, "phase_steps": self._phase_steps, "yaw": self._yaw,
                "retries": self.retries}
