"""The scripted expert on real LIBERO: LIBERO's task (its BDDL goal) -> a plan of primitives
(pick-and-place into / onto, open a drawer, turn on the stove; pushing is not written yet),
executed by the tabletop expert's controller (:class:`signvla.sim.expert.ScriptedPolicy`) with LIBERO's geometry.

Everything it knows comes from the observation's privileged keys, which
:class:`signvla.sim.libero.adapter.LiberoEnv` reads from the MuJoCo model: poses
(``<name>_pos`` / ``_quat``), each body's box in its own frame (``<name>_bbox``: grasp heights and
widths of the scanned meshes, the basket's opening), region sites (``<site>_pos`` / ``_size``)
and fixture joints (``<joint>_qpos``). It never reads images.

The scanned objects' frames are not upright (a bottle's long axis is often its local y), so each
step turns every object into the upright box the tabletop controller expects: world centre of
its box, the world-vertical half height, the two horizontal sides and the yaw of the first.

Which task: the instruction is looked up among the LIBERO suites' ``task.language`` prompts (the
first suite whose task's objects are all in the observation), and the task's BDDL goal decides
the plan; :func:`plan_for_goal` returns None for goals no primitive covers (``sim list`` marks
those tasks).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from signvla.policy.base import NOOP_ACTION, Observation, PolicyError
from signvla.sim.expert import R_DOWN, ExpertConfig, ScriptedPolicy, _quat_xyzw_to_mat, _rot_z
from signvla.sim.objects import Geom, ObjectSpec

# Suites searched for an instruction, in this order (libero_90 last: it repeats scenes).
SEARCH_ORDER = ("libero_object", "libero_spatial", "libero_goal", "libero_10", "libero_90")


# Region sites an object can be set down on (BDDL "on" targets that are sites, not objects).
PLACE_REGIONS = ("_cook_region", "_top_side", "wine_rack_1_top_region")  # the rack: set it on top
PUSH_ONLY = ("plate_1",)  # LIBERO-Goal pushes the plate (too flat to grasp); no push primitive yet
RIM_INSET = 0.012  # metres: a rim grasp closes this far inside the rim's outer edge
RIM_DEPTH = 0.02  # ... and this far below its top
DRAWER_REGIONS = ("_top_region", "_middle_region", "_bottom_region")  # LIBERO's wooden cabinet
HANDLE_GRIP_OUT = 0.0  # metres in front of the bar's centre where the grip site closes
DRAWER_PULL_LEAD = 0.04  # metres the pull's target runs ahead of the handle
DRAWER_OPEN = -0.14  # LIBERO's WoodenCabinet.is_open threshold (metres along the slide)
KNOB_GRIP_HEIGHT = 0.008  # metres above the stove knob's origin: the middle of its 1.3 cm collision disc
KNOB_TWIST = 1.2  # radians the wrist turns with the knob held (LIBERO: on from 0.5 rad)
KNOB_ON = 0.5  # LIBERO's FlatStove.turn_on threshold (radians)
HIGH_GRASP = 0.15  # metres above the table: a grasp this high approaches from HIGH_APPROACH
HIGH_APPROACH = 0.06  # metres above the grasp point
FINGER_REACH = 0.05  # metres: open fingertips' outer faces from the grip site, along the closing axis
FINGER_HALF_WIDTH = 0.012  # ... and their half width across it


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``-``b`` (xy)."""
    ab = b - a
    t = float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-9), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _footprint(centre: np.ndarray, along: np.ndarray, across: np.ndarray, half_along: float,
               half_across: float) -> np.ndarray:
    """Points covering a rectangle in xy (a 9 x 3 grid), for box distances."""
    a = np.linspace(-half_along, half_along, 9)
    b = np.linspace(-half_across, half_across, 3)
    return np.array([centre + i * along + j * across for i in a for j in b])


def _box_distance(points: np.ndarray, box: Upright) -> float:
    """Least xy distance from ``points`` to an upright box (negative: inside it, by how much)."""
    yaw = 2 * np.arctan2(box.quat[2], box.quat[3])
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    local = np.abs((points - box.centre[:2]) @ rot.T) - np.asarray(box.spec.half_size[:2])
    outside = np.linalg.norm(np.maximum(local, 0.0), axis=1)
    inside = np.minimum(local.max(axis=1), 0.0)
    return float((outside + inside).min())


@dataclass(frozen=True)
class Step:
    """One primitive of a plan."""

    kind: str  # "in" | "on" (pick ``object``, release it in/on ``target``) | "open" (``object``: a
    # drawer's region) | "turn_on" (``object``: the stove)
    object: str  # LIBERO instance name (``butter_1``), a drawer's region, or the stove
    target: str | None = None  # body or region site it goes to

    @property
    def relation(self) -> str:  # the tabletop controller's Goal field
        return self.kind


@dataclass(frozen=True)
class Plan:
    """A LIBERO task and the primitives that achieve its goal."""

    suite: str
    task_id: int
    instruction: str
    goal: tuple[tuple[str, ...], ...]  # the BDDL goal predicates
    steps: tuple[Step, ...]


@dataclass
class _Bound:
    """What the tabletop controller calls a task: ``.goal.object`` / ``.relation`` / ``.target``."""

    goal: Step
    plan: Plan = field(repr=False)


def plan_for_goal(goal: tuple[tuple[str, ...], ...], objects: tuple[str, ...]) -> tuple[Step, ...] | None:
    """The primitives for a BDDL goal (a conjunction, done in order), or None where a predicate
    has no primitive yet. ``objects``: the task's object instance names (not fixtures)."""
    steps: list[Step] = []
    for pred in goal:
        name = pred[0].lower()
        if name in ("in", "on") and len(pred) == 3:
            what, where = pred[1], pred[2]
            if what not in objects:
                return None
            if where.endswith("_contain_region"):  # the basket's inside
                steps.append(Step("in", what, where[: -len("_contain_region")]))
            elif where in objects:
                steps.append(Step(name, what, where))
            elif name == "on" and where.endswith(PLACE_REGIONS) and what not in PUSH_ONLY:
                steps.append(Step("on", what, where))  # a region site: the stove, the cabinet top
            else:
                return None  # into a closed drawer, pushing: not covered yet
        elif name == "open" and len(pred) == 2 and pred[1].endswith(DRAWER_REGIONS):
            steps.append(Step("open", pred[1]))  # a drawer of LIBERO's wooden cabinet
        elif name == "turnon" and len(pred) == 2 and f"{pred[1]}".startswith("flat_stove"):
            steps.append(Step("turn_on", pred[1]))  # the stove's knob: grasp it and twist
        else:
            return None
    return tuple(steps) or None


@cache
def _goal_of(suite: str, task_id: int) -> tuple[tuple[str, ...], ...]:
    from signvla.sim.libero.adapter import bddl_path
    from signvla.sim.libero.compat import import_libero

    problem = import_libero().envs.bddl_utils.robosuite_parse_problem(str(bddl_path(suite, task_id)))
    return tuple(tuple(str(x) for x in p) for p in problem["goal_state"])


@cache
def task_plan(suite: str, task_id: int) -> Plan:
    """The plan of one LIBERO task (``steps`` empty: the expert does not cover it)."""
    from signvla.sim.libero.adapter import libero_task_specs

    spec = libero_task_specs(suite)[task_id]
    goal = _goal_of(suite, task_id)
    objects = tuple(n for n in spec.objects if _is_object_name(n))
    steps = plan_for_goal(goal, objects)
    return Plan(suite, task_id, spec.instruction, goal, steps or ())


def _is_object_name(name: str) -> bool:
    return name != "floor" and not name.startswith(("wooden_cabinet", "flat_stove", "wine_rack",
                                                     "white_cabinet", "microwave", "main_table"))


def covered(suite: str, task_id: int) -> bool:
    """Does the scripted expert have a plan for this LIBERO task?"""
    return bool(task_plan(suite, task_id).steps)


def find_plan(obs: Observation, instruction: str) -> Plan:
    """The plan for ``instruction`` in the scene ``obs`` shows (PolicyError if none)."""
    from signvla.sim.libero.adapter import libero_task_specs

    norm = " ".join(instruction.lower().split())
    for suite in SEARCH_ORDER:
        for spec in libero_task_specs(suite):
            if spec.instruction != norm:
                continue
            if not all(f"{n}_pos" in obs for n in spec.objects if _is_object_name(n)):
                continue  # the same words in another suite's scene
            plan = task_plan(suite, spec.task_id)
            if not plan.steps:
                raise PolicyError(f"scripted expert has no plan for LIBERO {suite} task "
                                  f"{spec.task_id} ({norm!r}; goal {plan.goal})")
            return plan
    raise PolicyError(f"scripted expert knows no LIBERO task with instruction {instruction!r} "
                      "in this scene")


def task_positions(suite: str, task_id: int, obs: Observation) -> np.ndarray | None:
    """World positions of the task's first object and of where it must go, (6,): the
    ``observation.environment_state`` of real-LIBERO demos, as :func:`signvla.sim.tabletop.task_positions`
    gives for the tabletop (auxiliary targets for learned policies; never a policy input).
    None where the expert has no plan for the task or ``obs`` lacks the privileged keys."""
    steps = task_plan(suite, task_id).steps
    if not steps or steps[0].kind not in ("in", "on"):
        return None
    step = steps[0]
    try:
        here = np.asarray(obs[f"{step.object}_pos"], dtype=np.float64)
        there = np.asarray(obs[f"{step.target}_pos"], dtype=np.float64)
    except KeyError:
        return None
    return np.concatenate([here[:3], there[:3]]).astype(np.float32)


def is_libero_observation(obs: Observation) -> bool:
    """LIBERO's observations carry ``object-state`` and ``<name>_<n>_to_robot0_eef_pos``."""
    return "object-state" in obs or any(k.endswith("_to_robot0_eef_pos") for k in obs)


@dataclass(frozen=True)
class Upright:
    """An object seen as the tabletop controller expects it: an upright box."""

    spec: ObjectSpec  # half sizes (side a, side b, vertical), role
    centre: np.ndarray  # world centre of its box
    quat: np.ndarray  # (x, y, z, w): rotation about world z by the yaw of side a

    @property
    def bottom(self) -> float:
        return float(self.centre[2] - self.spec.half_size[2])

    @property
    def top(self) -> float:
        return float(self.centre[2] + self.spec.half_size[2])


def _privileged(obs: Observation, *keys: str) -> list[np.ndarray]:
    """The observation's values under ``keys`` as float arrays (PolicyError naming a missing one)."""
    try:
        return [np.asarray(obs[k], dtype=float) for k in keys]
    except KeyError as exc:
        raise PolicyError(f"scripted expert needs privileged key {exc} (LiberoConfig(privileged=True))") from None


def upright(name: str, obs: Observation, role: str = "graspable") -> Upright:
    """The upright box of body ``name`` from its pose and its body-frame box."""
    pos, quat, box = _privileged(obs, f"{name}_pos", f"{name}_quat", f"{name}_bbox")
    r = _quat_xyzw_to_mat(quat)
    lo, hi = box[:3], box[3:]
    half = np.maximum((hi - lo) / 2, 1e-3)
    centre = pos + r @ ((lo + hi) / 2)
    up = int(np.argmax(np.abs(r[2])))
    a, b = (i for i in range(3) if i != up)
    vertical = float(np.abs(r[2]) @ half)
    yaw = float(np.arctan2(r[1, a], r[0, a]))
    sides = (float(half[a]), float(half[b]), vertical)
    interior = (max(sides[0] - 0.012, 0.01), max(sides[1] - 0.012, 0.01)) if role == "container" else (0.0, 0.0)
    spec = ObjectSpec(name=name, geoms=(Geom("box", sides),), half_size=sides, role=role,
                      interior=interior)
    return Upright(spec, centre, np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]))


def _region(site: str, obs: Observation) -> Upright:
    """A BDDL region site as a flat surface: its centre and MuJoCo size (half extents)."""
    pos, size = _privileged(obs, f"{site}_pos", f"{site}_size")
    half = (float(size[0]), float(size[1] if len(size) > 1 else size[0]), float(size[2] if len(size) > 2 else 0.001))
    spec = ObjectSpec(name=site, geoms=(Geom("box", half),), half_size=half, role="surface")
    return Upright(spec, pos, np.array([0.0, 0.0, 0.0, 1.0]))


class LiberoExpert(ScriptedPolicy):
    """The scripted expert for real LIBERO tasks (see the module docstring)."""

    def __init__(self, config: ExpertConfig = ExpertConfig()) -> None:
        self._plan: Plan | None = None
        self._step = 0
        self._view: dict[str, Upright] = {}
        self._table: float | None = None
        super().__init__(config)

    def reset(self) -> None:
        self._plan, self._step, self._table = None, 0, None
        super().reset()

    def _restart(self) -> None:
        super()._restart()
        self._r_override: np.ndarray | None = None  # a hand orientation other than pointing down
        self._rim: np.ndarray | None = None  # rim grasp: grip point minus object centre (xy)
        self._held_dxy: np.ndarray | None = None  # grip site minus object centre once lifted
        self._start_bottom: float | None = None  # held object's bottom when the step began
        self._fixtures: list[Upright] = []

    # -- the plan ------------------------------------------------------------------------
    def _bind(self, instruction: str) -> _Bound:  # type: ignore[override]
        assert self._plan is not None
        return _Bound(self._plan.steps[self._step], self._plan)

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        if self._plan is None or self._instruction != instruction:
            if self._plan is not None:
                self._restart()
            self._plan, self._step = find_plan(obs, instruction), 0
            self._instruction = instruction
        step = self._plan.steps[self._step]
        if self.phase == "done" and self._step + 1 < len(self._plan.steps):
            self._step += 1  # the next primitive of the plan (after a drawer is opened)
            self._restart()
            step = self._plan.steps[self._step]
        if step.kind == "turn_on":
            return self._turn_on(obs, step)
        if step.kind == "open":
            return self._open(obs, step)
        self._view = self._scene(obs, step)
        if self._table is None:  # the surface everything stands on at the start
            self._table = min(u.bottom for u in self._view.values())
        if self.phase == "done":
            return NOOP_ACTION[None].copy()
        if self.phase == "approach" and self._phase_steps > 2 * self.config.phase_budget:
            self._retry()  # cannot get there (a joint limit, an obstacle): another grasp
        held = self._view.get(step.object)
        if held is not None:
            if self._start_bottom is None:
                self._start_bottom = held.bottom
            if self.phase in ("approach", "reopen"):
                self._held_dxy = None
            elif self.phase == "lift" and self._held_dxy is None:
                self._held_dxy = np.asarray(obs["robot0_eef_pos"], dtype=float)[:2] - held.centre[:2]
        return super().infer(obs, instruction)

    def _hand_rotation(self) -> np.ndarray:
        return self._r_override if self._r_override is not None else super()._hand_rotation()

    def _open(self, obs: Observation, step: Step) -> np.ndarray:
        """Pull a drawer of LIBERO's wooden cabinet open by its handle. The handles are stacked
        7 cm apart and stand 2.7 cm off the fronts, so no hand pointing down reaches a lower
        one: the gripper turns to point into the cabinet, fingers closing vertically, comes in
        level with the handle from 10 cm in front, closes on the bar and pulls along the
        drawer's slide until LIBERO counts it open (joint < -0.14 m)."""
        c = self.config
        cab, level = step.object[: -len("_region")].rsplit("_", 1)  # wooden_cabinet_1, middle
        part = f"{cab}_cabinet_{level}"
        eef, quat, body, body_quat, bar, axis, slide = _privileged(
            obs, "robot0_eef_pos", "robot0_eef_quat", f"{part}_pos", f"{part}_quat",
            f"{part}_handle", f"{part}_slide_axis", f"{cab}_{level}_level_qpos")
        r_cur, r_body, slide = _quat_xyzw_to_mat(quat), _quat_xyzw_to_mat(body_quat), float(slide.reshape(-1)[0])
        pull = r_body @ -axis  # LIBERO's drawers open towards negative slide values
        pull[2] = 0.0
        pull /= max(float(np.linalg.norm(pull)), 1e-9)
        handle = body + r_body @ bar
        grip = handle + pull * HANDLE_GRIP_OUT  # where the grip site closes on the bar
        if self._table is None:
            self._table = float(body[2])
        into = -pull  # the approach axis: into the cabinet
        up = np.array([0.0, 0.0, 1.0])
        self._r_override = np.column_stack([np.cross(up, into), up, into])
        self._phase_steps += 1
        front = handle + pull * 0.10
        gripper, target = -1.0, eef.copy()
        if self.phase == "approach":  # rise, then come round to the front at handle height
            if self._phase_steps < 25 and np.linalg.norm(front[:2] - eef[:2]) > 0.05:
                target = np.array([front[0], front[1], max(front[2], eef[2])])
            else:
                target = front
            if self._reached(eef, front, r_cur, tol=c.pos_tol * 1.5):
                self._next("insert")
        elif self.phase == "insert":
            target = eef + np.clip(grip - eef, -c.descend_step, c.descend_step)
            if np.linalg.norm(grip - eef) < c.pos_tol or self._phase_steps > c.phase_budget:
                self._next("close")
        elif self.phase == "close":
            target, gripper = grip, 1.0
            if self._phase_steps >= c.close_steps:
                self._next("pull")
        elif self.phase == "pull":
            gripper = 1.0
            target = grip + pull * DRAWER_PULL_LEAD
            if slide < DRAWER_OPEN - 0.01 or self._phase_steps > 2 * c.phase_budget:
                self._next("open")
        elif self.phase == "open":
            target = eef.copy()
            if self._phase_steps >= c.open_steps:
                self._next("retreat")
        elif self.phase == "retreat":
            target = eef + pull * 0.02 + np.array([0.0, 0.0, 0.01])
            if self._phase_steps >= 15:
                self._next("done" if slide < DRAWER_OPEN else "approach")
        else:
            return NOOP_ACTION[None].copy()
        return self._action(target, eef, r_cur, gripper)

    def _turn_on(self, obs: Observation, step: Step) -> np.ndarray:
        """LIBERO's stove knob (``<stove>_button``: a hinge about world z, on at >= 0.5 rad)
        is a 7 cm disc whose collision geometry is only its bottom 1.3 cm: close the fingers
        across it there and turn the wrist by KNOB_TWIST, counter-clockwise (the joint's
        positive sense), then let go and rise."""
        c = self.config
        eef, quat, knob, angle = _privileged(obs, "robot0_eef_pos", "robot0_eef_quat",
                                             f"{step.object}_button_pos", f"{step.object}_button_qpos")
        r_cur, angle = _quat_xyzw_to_mat(quat), float(angle.reshape(-1)[0])
        if self._table is None:
            self._table = float(knob[2])
        self._phase_steps += 1
        grip_z = knob[2] + KNOB_GRIP_HEIGHT
        above = np.array([knob[0], knob[1], grip_z + c.approach_height])
        gripper, target = -1.0, eef.copy()
        if self.phase == "approach":
            self._yaw = -KNOB_TWIST / 2
            target = above if self._phase_steps > 2 else np.array([eef[0], eef[1], max(eef[2], above[2])])
            if np.linalg.norm(target[:2] - eef[:2]) < c.align_tol and self._reached(eef, target, r_cur, 3 * c.pos_tol):
                self._next("descend")
        elif self.phase == "descend":
            target = np.array([knob[0], knob[1], max(grip_z, eef[2] - c.descend_step)])
            self._z_hist.append(float(eef[2]))
            landed = len(self._z_hist) > 6 and abs(self._z_hist[-6] - eef[2]) < 0.001 and eef[2] < grip_z + 0.03
            if abs(eef[2] - grip_z) < c.pos_tol or landed or self._phase_steps > c.phase_budget:
                self._next("close")
        elif self.phase == "close":
            target, gripper = np.array([knob[0], knob[1], grip_z]), 1.0
            if self._phase_steps >= c.close_steps:
                self._next("twist")
        elif self.phase == "twist":
            target, gripper = np.array([knob[0], knob[1], grip_z]), 1.0
            self._yaw = KNOB_TWIST / 2
            if angle >= KNOB_ON + 0.1 or self._phase_steps > c.phase_budget:
                self._next("open")
        elif self.phase == "open":
            target = np.array([knob[0], knob[1], grip_z])
            if self._phase_steps >= c.open_steps:
                self._next("retreat")
        elif self.phase == "retreat":
            target = np.array([eef[0], eef[1], eef[2] + 0.05])
            if self._phase_steps >= 15:
                self._next("done" if angle >= KNOB_ON else "approach")
        else:
            return NOOP_ACTION[None].copy()
        return self._action(target, eef, r_cur, gripper)

    def _scene(self, obs: Observation, step: Step) -> dict[str, Upright]:
        """Every object LIBERO reports (``<name>_to_robot0_eef_pos``) as an upright box; the
        fixtures and their parts (pose and box, no ``_to_robot0_eef_pos``) in ``_fixtures``."""
        names = [k[: -len("_to_robot0_eef_pos")] for k in obs if k.endswith("_to_robot0_eef_pos")]
        bodies = [k[:-5] for k in obs if k.endswith("_bbox") and k[:-5] not in names and f"{k[:-5]}_quat" in obs]
        # a fixture with parts counts by its parts: its own box is of its build-time shape (a
        # drawer pulled out since is not in it)
        roots = [b for b in bodies if not any(b.startswith(f"{o}_") for o in bodies)]
        stale = {r for r in roots if any(o.startswith(f"{r}_") for o in bodies)}
        self._fixtures = [upright(b, obs) for b in bodies if b not in stale]
        view = {n: upright(n, obs, "container" if (n == step.target and step.kind == "in") else
                           "surface" if n == step.target else "graspable") for n in names}
        if step.target is not None and step.target not in view:  # a region site
            view[step.target] = _region(step.target, obs)
        return view

    # -- geometry hooks of the controller ------------------------------------------------
    @property
    def table_z(self) -> float:  # type: ignore[override]
        return 0.0 if self._table is None else self._table

    def _spec(self, name: str) -> ObjectSpec:  # type: ignore[override]
        return self._view[name].spec

    def _pose(self, obs: Observation, name: str) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[override]
        u = self._view.get(name)
        if u is None:
            raise PolicyError(f"scripted expert: no object {name!r} in the observation")
        return u.centre, u.quat

    def _neighbours(self, obs: Observation, held: str) -> list[tuple[ObjectSpec, np.ndarray]]:
        return [(u.spec, u.centre) for n, u in self._view.items()
                if n != held and not n.endswith(("_region", "_side"))]

    def _grasp_xy(self, opos: np.ndarray) -> np.ndarray:
        xy = np.asarray(opos[:2], dtype=float)
        return xy if self._rim is None else xy + self._rim

    def _hand_clearance(self, yaw: float, obs: Observation, task: Any, held: ObjectSpec,
                        opos: np.ndarray) -> float:
        """The hand's room (the tabletop rule), and also the open fingers' own: an object lower
        than the hand but taller than the fingertips (a ramekin beside a bowl's rim) is pinched
        with the bowl and carried off, or jams the finger on the way down."""
        best = super()._hand_clearance(yaw, obs, task, held, opos)
        c = self.config
        close = (_rot_z(yaw) @ R_DOWN)[:, 1][:2]
        perp = np.array([-close[1], close[0]])
        tips = self._grasp_z(held, opos) - 0.01
        hand_bottom = self._grasp_z(held, opos) + c.hand_height
        for spec, p in self._neighbours(obs, task.goal.object):
            top = p[2] + spec.half_size[2]
            if top < tips or top >= hand_bottom:
                continue  # under the fingertips, or already the hand's rule
            rel = p[:2] - opos[:2]
            da = max(abs(float(rel @ close)) - FINGER_REACH, 0.0)
            dp = max(abs(float(rel @ perp)) - FINGER_HALF_WIDTH, 0.0)
            best = min(best, float(np.hypot(da, dp)) - spec.footprint_radius)
        # fixtures (a cabinet beside the bowl): their boxes, not circles (a cabinet's circle
        # would cover half the table)
        hand = _footprint(opos[:2], close, perp, c.hand_half_length, c.hand_half_width)
        fingers = _footprint(opos[:2], close, perp, FINGER_REACH, FINGER_HALF_WIDTH)
        for f in self._fixtures:
            if f.top < tips:
                continue  # under the fingertips
            if _box_distance(opos[None, :2], f) < 0 and f.bottom < opos[2]:  # it stands in or on it
                if f.top > tips + 0.02:  # walls above the fingertips (a drawer): keep the fingers off them
                    best = min(best, -max(_box_distance(p[None], f) for p in fingers))
                continue
            pts = hand if f.top >= hand_bottom else fingers
            best = min(best, _box_distance(pts, f))
        return best

    def _approach_height(self, spec: ObjectSpec, pos: np.ndarray) -> float:
        """Lower over an object standing high (a bowl on the cabinet, 25 cm up): at the usual
        10 cm the arm, reaching up and out, is near full stretch and stalls on the way down."""
        high = self._grasp_z(spec, pos) - self.table_z > HIGH_GRASP
        return min(self.config.approach_height, HIGH_APPROACH) if high else self.config.approach_height

    def _travel_z(self, eef: np.ndarray, target: np.ndarray) -> float:
        """Above every fixture the hand would pass on the straight way to the approach point
        (the hand, 22 cm long, sweeps into a cabinet's side at a bowl's approach height), until
        the grip site is within 3 cm of it; the last bit is then a short way down."""
        z = float(target[2])
        if np.linalg.norm(target[:2] - eef[:2]) < 0.03:
            return z
        reach = self.config.hand_half_length + 0.02
        for f in self._fixtures:
            if _segment_distance(f.centre[:2], eef[:2], target[:2]) < np.hypot(*f.spec.half_size[:2]) + reach:
                z = max(z, f.top + self.config.hand_height + 0.03)
        return z

    def _grasp_yaw(self, spec: ObjectSpec, quat: np.ndarray, obs: Observation | None = None,
                   task: Any = None, opos: np.ndarray | None = None) -> float:
        """Objects too wide to span (bowls): a rim grasp, the fingers across the wall on the
        side with the most room for the hand (ties: the side facing the robot)."""
        c = self.config
        self._rim = None
        if 2 * min(spec.half_size[:2]) <= c.max_grasp_width or obs is None or opos is None:
            return super()._grasp_yaw(spec, quat, obs, task, opos)
        radius = min(spec.half_size[:2]) - RIM_INSET
        close = np.arctan2(-1.0, 0.0)  # R_DOWN's closing axis (world -y) at yaw 0
        scored = []
        for theta in np.linspace(-np.pi, np.pi, 12, endpoint=False):
            off = radius * np.array([np.cos(theta), np.sin(theta)])
            yaw = float((theta - close + np.pi / 2) % np.pi - np.pi / 2)
            point = np.array([opos[0] + off[0], opos[1] + off[1], opos[2]])
            room = min(self._hand_clearance(yaw, obs, task, spec, point), 0.03)
            # the least wrist turn (the Panda's last joint runs out near +-90 degrees when
            # reaching far to a side), then the side nearer the robot's centre line
            scored.append(((-round(room, 3), round(abs(yaw), 1), round(abs(point[1]), 3),
                            float(np.cos(theta))), yaw, off))
        scored.sort(key=lambda t: t[0])
        _, yaw, off = scored[self.retries % len(scored)]
        self._rim = off
        return yaw

    def _grasp_z(self, spec: ObjectSpec, pos: np.ndarray) -> float:
        if self._rim is not None:  # the wall, a little below the rim
            return max(pos[2] + spec.half_size[2] - RIM_DEPTH, self.table_z + self.config.min_grasp_height)
        return super()._grasp_z(spec, pos)

    def _carry_z(self, obs: Observation, task: Any, held: ObjectSpec) -> float:
        """Above every object, the held one's own start (it may stand on a cabinet), and the
        fixtures under the straight way to the target."""
        z = super()._carry_z(obs, task, held)
        base = self.config.clearance + held.half_size[2] + self._grasp_offset
        if self._start_bottom is not None:
            z = max(z, self._start_bottom + base)
        start = self._view[task.goal.object].centre[:2]
        xy, _ = self._place_target(obs, task, held)
        for f in self._fixtures:
            if _segment_distance(f.centre[:2], start, xy) < np.hypot(*f.spec.half_size[:2]) + 0.05:
                z = max(z, f.top + base)
        return float(z)

    def _place_target(self, obs: Observation, task: Any, held: ObjectSpec) -> tuple[np.ndarray, float]:
        """The tabletop controller's target for the object's centre, shifted by where the
        fingers hold it (a rim grasp holds a bowl 5 cm off its centre)."""
        xy, z = super()._place_target(obs, task, held)
        if self._held_dxy is not None:
            xy = xy + self._held_dxy
        return xy, z

    def debug_state(self) -> dict[str, Any]:
        out = super().debug_state()
        out["step"] = self._step
        return out
