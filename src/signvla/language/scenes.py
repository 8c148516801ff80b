"""Scene catalogs: the objects a signer can name and the tasks a scene can execute.

A scene is pure data: its objects (names as the instruction uses them, plus aliases), and its
tasks, each with the exact instruction string the policy is conditioned on and the structured
command it means. The translator accepts only commands that match a task, so what reaches the
robot is always one of the scene's own strings.

* ``object`` mirrors LIBERO-Object (LIBERO's exact strings, task ids 0..9).
* ``goal`` is the tabletop goal suite of the simulation stage (issue 6), built from the
  vocabulary's signable objects.
* ``libero_goal`` is real LIBERO-Goal with LIBERO's own instruction strings and task ids (as in
  LIBERO's BDDL files; PROTOCOLS.md section 4 words a few of them differently, e.g. "open the
  middle layer of the drawer" - LIBERO's strings win). One task cannot be signed; it is listed
  with the reason.
* ``libero_object``, ``libero_spatial`` and ``libero_10`` are the other real LIBERO suites, with
  LIBERO's own ``task.language`` strings and task ids (a test compares them with the installed
  LIBERO's task lists); tasks the 33 signs and fingerspelling cannot express carry the reason.
  LIBERO-Spatial names its bowl by where it stands (``PICK BOWL ON S T O V E PUT ON PLATE``).
* ``signs`` is an open scene: every object the 33 signs can name, no task list; commands are
  worded by :mod:`signvla.language.templates` and carry no task id.

The simulation stage owns the suites themselves (``signvla.sim.suites``); a test checks that the
two catalogs agree when that module is present.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from signvla.language.command import Command
from signvla.vocab import GLOSS_KIND, GlossKind


@dataclass(frozen=True)
class SceneObject:
    """An object a signer can name."""

    name: str  # as the instructions say it, lower case ("cream cheese", "bbq sauce")
    aliases: tuple[str, ...] = ()  # other accepted phrases ("bbq", "oj"), lower case
    head_noun: str = ""  # the word that alone names it, if not the last one ("bowl" for "black
    #   bowl on the stove"); "" = the last word
    signing: str = ""  # the phrase glosses_for signs (one of name/aliases); "" = the name

    def __post_init__(self) -> None:
        for phrase in (self.name, *self.aliases):
            if not phrase or phrase != phrase.strip().lower() or "  " in phrase:
                raise ValueError(f"object phrase {phrase!r} must be lower case, single-spaced")
        if self.signing and self.signing not in (self.name, *self.aliases):
            raise ValueError(f"signing phrase {self.signing!r} of {self.name!r} must be its name "
                             f"or one of its aliases {self.aliases}")
        if self.head_noun and self.head_noun not in self.name.split():
            raise ValueError(f"head noun {self.head_noun!r} is not a word of {self.name!r}")

    @property
    def words(self) -> tuple[str, ...]:
        return tuple(self.name.split())

    @property
    def head(self) -> str:
        """The head noun (the last word unless ``head_noun`` says otherwise): ``CHEESE`` alone
        names the cream cheese when unique."""
        return self.head_noun or self.words[-1]


@dataclass(frozen=True)
class Task:
    """One executable task of a scene."""

    task_id: int  # index in the suite (LIBERO's task id for LIBERO suites)
    instruction: str  # the exact string the policy expects
    command: Command | None  # what it means; None when the vocabulary cannot express it
    unsignable: str = ""  # why it cannot be signed (only when command is None)

    def __post_init__(self) -> None:
        if (self.command is None) != bool(self.unsignable):
            raise ValueError(f"task {self.task_id} {self.instruction!r}: give a command or "
                             f"the reason it cannot be signed, not both")


@dataclass(frozen=True)
class Scene:
    """A scene's catalog."""

    name: str  # registry name ("object", "goal", ...)
    description: str  # one line for listings
    objects: tuple[SceneObject, ...]  # every nameable object, targets included
    tasks: tuple[Task, ...] = ()  # the executable tasks, by task id
    open_world: bool = False  # True: any well-formed command over the objects is accepted
    templated: bool = True  # True: every task string equals templates.render(task.command)
    _by_name: dict[str, SceneObject] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = [o.name for o in self.objects]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"scene {self.name!r} repeats objects {dup}")
        object.__setattr__(self, "_by_name", {o.name: o for o in self.objects})
        for t in self.tasks:
            if t.command is None:
                continue
            for part in (t.command.object, t.command.target):
                if part is not None and part not in self._by_name:
                    raise ValueError(f"scene {self.name!r} task {t.task_id} uses {part!r}, "
                                     f"which is not among its objects")
        ids = [t.task_id for t in self.tasks]
        if len(set(ids)) != len(ids):
            raise ValueError(f"scene {self.name!r} repeats task ids")

    def object(self, name: str) -> SceneObject:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"scene {self.name!r} has no object {name!r}; objects: "
                           f"{', '.join(self._by_name)}") from None

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    @property
    def signable_tasks(self) -> tuple[Task, ...]:
        return tuple(t for t in self.tasks if t.command is not None)

    def task(self, task_id: int) -> Task:
        for t in self.tasks:
            if t.task_id == task_id:
                return t
        raise KeyError(f"scene {self.name!r} has no task {task_id}; ids: "
                       f"{', '.join(str(t.task_id) for t in self.tasks)}")

    def matching_tasks(self, cmd: Command) -> list[Task]:
        """Tasks whose command ``cmd`` means (relation None matches either relation)."""
        out = []
        for t in self.signable_tasks:
            c = t.command
            if (c.family == cmd.family and c.object == cmd.object and c.target == cmd.target
                    and c.direction == cmd.direction
                    and (cmd.relation is None or cmd.relation == c.relation)):
                out.append(t)
        return out

    def glosses_for(self, name: str) -> tuple[str, ...]:
        """A shortest gloss sequence naming object ``name``: signs where the vocabulary has
        them, fingerspelled letters (one letter gloss each) for the other words."""
        out: list[str] = []
        obj = self.object(name)
        for w in (obj.signing or obj.name).split():
            g = w.upper()
            if GLOSS_KIND.get(g) in (GlossKind.OBJECT, GlossKind.RELATION):
                out.append(g)
            else:
                out.extend(ch for ch in g if ch.isalpha())
        return tuple(out)

    def to_dict(self) -> dict:
        return {
            "name": self.name, "description": self.description, "open_world": self.open_world,
            "objects": [{"name": o.name, "aliases": list(o.aliases),
                         "glosses": list(self.glosses_for(o.name))} for o in self.objects],
            "tasks": [{"task_id": t.task_id, "instruction": t.instruction,
                       "command": t.command.to_dict() if t.command else None,
                       "unsignable": t.unsignable or None} for t in self.tasks],
        }


def _pp(task_id: int, obj: str) -> Task:
    return Task(task_id, f"pick up the {obj} and place it in the basket",
                Command("pick_place", obj, target="basket", relation="in"))


def _put(task_id: int, obj: str, rel: str, target: str, text: str | None = None) -> Task:
    return Task(task_id, text or f"put the {obj} {rel} the {target}",
                Command("put", obj, target=target, relation=rel))


def _pp_on(task_id: int, obj: str) -> Task:
    """LIBERO-Spatial's "pick up the <bowl> and place it on the plate"."""
    return Task(task_id, f"pick up the {obj} and place it on the plate",
                Command("pick_place", obj, target="plate", relation="on"))


def _move(task_id: int, obj: str, direction: str) -> Task:
    return Task(task_id, f"move the {obj} to the {direction}",
                Command("move", obj, direction=direction))


LIBERO_OBJECT_ITEMS: tuple[str, ...] = (
    "alphabet soup", "cream cheese", "salad dressing", "bbq sauce", "ketchup", "tomato sauce",
    "butter", "milk", "chocolate pudding", "orange juice",
)

OBJECT_SCENE = Scene(
    name="object",
    description="LIBERO-Object: pick up a grocery item and place it in the basket (LIBERO's strings)",
    objects=(
        SceneObject("alphabet soup"),
        SceneObject("cream cheese"),
        SceneObject("salad dressing"),
        SceneObject("bbq sauce", aliases=("bbq", "barbecue sauce", "barbecue")),
        SceneObject("ketchup"),
        SceneObject("tomato sauce"),
        SceneObject("butter"),
        SceneObject("milk"),
        SceneObject("chocolate pudding"),
        SceneObject("orange juice", aliases=("oj",)),
        SceneObject("basket"),
    ),
    tasks=tuple(_pp(i, o) for i, o in enumerate(LIBERO_OBJECT_ITEMS)),
)

GOAL_SCENE = Scene(
    name="goal",
    description="Tabletop goal suite: put / move the vocabulary's objects (synthetic scene)",
    objects=tuple(SceneObject(n) for n in (
        "bowl", "plate", "cup", "box", "apple", "ball", "basket", "bottle", "phone", "book")),
    tasks=(
        _put(0, "bowl", "on", "plate"),
        _put(1, "cup", "in", "box"),
        _move(2, "apple", "left"),
        _put(3, "ball", "in", "basket"),
        _put(4, "apple", "in", "bowl"),
        _move(5, "bottle", "right"),
        _put(6, "phone", "on", "book"),
        _put(7, "cup", "on", "plate"),
        _put(8, "book", "in", "basket"),
        _move(9, "ball", "right"),
    ),
)

LIBERO_GOAL_SCENE = Scene(
    name="libero_goal",
    description="LIBERO-Goal (real LIBERO's strings and task ids); 9 of 10 tasks signable",
    objects=(
        SceneObject("bowl"), SceneObject("plate"), SceneObject("stove"),
        SceneObject("cream cheese"), SceneObject("wine bottle", aliases=("wine",)),
        SceneObject("rack", aliases=("wine rack",)), SceneObject("cabinet"),
        SceneObject("middle drawer", aliases=("middle",)),
        SceneObject("top drawer"),
    ),
    tasks=(
        Task(0, "open the middle drawer of the cabinet", Command("open", "middle drawer")),
        _put(1, "bowl", "on", "stove"),
        _put(2, "wine bottle", "on", "cabinet", "put the wine bottle on top of the cabinet"),
        _put(3, "bowl", "in", "top drawer", "open the top drawer and put the bowl inside"),
        _put(4, "bowl", "on", "cabinet", "put the bowl on top of the cabinet"),
        Task(5, "push the plate to the front of the stove", None,
             unsignable="no PUSH sign and no 'front of' relation or direction in the vocabulary"),
        _put(6, "cream cheese", "in", "bowl"),
        Task(7, "turn on the stove", Command("turn_on", "stove")),
        _put(8, "bowl", "on", "plate"),
        _put(9, "wine bottle", "on", "rack"),
    ),
    templated=False,
)

LIBERO_OBJECT_SCENE = replace(
    OBJECT_SCENE, name="libero_object",
    description="LIBERO-Object (real LIBERO's strings and task ids); 10 of 10 tasks signable")


def _bowl(where: str, *aliases: str) -> SceneObject:
    """A LIBERO-Spatial black bowl, named by where it stands; signed by its first alias."""
    return SceneObject(f"black bowl {where}", aliases, head_noun="bowl", signing=aliases[0])


_NO_NEXT_TO = "no sign for 'next to' (the vocabulary's relations are IN and ON)"
LIBERO_SPATIAL_SCENE = Scene(
    name="libero_spatial",
    description="LIBERO-Spatial (real LIBERO's strings and task ids): the black bowl named by where "
                "it stands; 5 of 10 tasks signable",
    objects=(
        SceneObject("plate"),
        _bowl("on the cookie box", "bowl on cookie box", "bowl on the cookie box"),
        _bowl("in the top drawer of the wooden cabinet", "bowl in drawer", "bowl in top drawer",
              "bowl in the top drawer", "bowl in cabinet"),
        _bowl("on the ramekin", "bowl on ramekin", "bowl on the ramekin"),
        _bowl("on the stove", "bowl on stove", "bowl on the stove"),
        _bowl("on the wooden cabinet", "bowl on cabinet", "bowl on wooden cabinet",
              "bowl on the cabinet"),
    ),
    tasks=(
        Task(0, "pick up the black bowl between the plate and the ramekin and place it on the plate",
             None, unsignable="no sign for 'between' (the vocabulary's relations are IN and ON)"),
        Task(1, "pick up the black bowl next to the ramekin and place it on the plate", None,
             unsignable=_NO_NEXT_TO),
        Task(2, "pick up the black bowl from table center and place it on the plate", None,
             unsignable="no sign for 'from' or 'center': the bowl's place cannot be said"),
        _pp_on(3, "black bowl on the cookie box"),
        _pp_on(4, "black bowl in the top drawer of the wooden cabinet"),
        _pp_on(5, "black bowl on the ramekin"),
        Task(6, "pick up the black bowl next to the cookie box and place it on the plate", None,
             unsignable=_NO_NEXT_TO),
        _pp_on(7, "black bowl on the stove"),
        Task(8, "pick up the black bowl next to the plate and place it on the plate", None,
             unsignable=_NO_NEXT_TO),
        _pp_on(9, "black bowl on the wooden cabinet"),
    ),
    templated=False,
)

_TWO_COMMANDS = "two commands in one task (the grammar reads one command per instruction)"
_BOTH = "two objects at once: no sign for 'both ... and'"
LIBERO_10_SCENE = Scene(
    name="libero_10",
    description="LIBERO-10 / LIBERO-Long (real LIBERO's strings and task ids): long-horizon "
                "tasks; 1 of 10 signable",
    objects=(
        SceneObject("book"),
        SceneObject("back compartment of the caddy", ("caddy", "back compartment"),
                    head_noun="caddy", signing="caddy"),
    ),
    tasks=(
        Task(0, "put both the alphabet soup and the tomato sauce in the basket", None,
             unsignable=_BOTH),
        Task(1, "put both the cream cheese box and the butter in the basket", None,
             unsignable=_BOTH),
        Task(2, "turn on the stove and put the moka pot on it", None, unsignable=_TWO_COMMANDS),
        Task(3, "put the black bowl in the bottom drawer of the cabinet and close it", None,
             unsignable=_TWO_COMMANDS + "; no CLOSE sign"),
        Task(4, "put the white mug on the left plate and put the yellow and white mug on the "
                "right plate", None, unsignable=_TWO_COMMANDS),
        Task(5, "pick up the book and place it in the back compartment of the caddy",
             Command("pick_place", "book", target="back compartment of the caddy", relation="in")),
        Task(6, "put the white mug on the plate and put the chocolate pudding to the right of the "
                "plate", None, unsignable=_TWO_COMMANDS),
        Task(7, "put both the alphabet soup and the cream cheese box in the basket", None,
             unsignable=_BOTH),
        Task(8, "put both moka pots on the stove", None, unsignable=_BOTH),
        Task(9, "put the yellow and white mug in the microwave and close it", None,
             unsignable=_TWO_COMMANDS + "; no CLOSE sign"),
    ),
    templated=False,
)

SIGNS_SCENE = Scene(
    name="signs",
    description="Open scene: any well-formed command over the objects the 33 signs can name",
    objects=tuple(SceneObject(n) for n in (
        "apple", "ball", "basket", "book", "bottle", "bowl", "box", "butter", "cream cheese",
        "cup", "milk", "phone", "plate", "tomato sauce")),
    open_world=True,
)

SCENES: dict[str, Scene] = {s.name: s for s in (
    OBJECT_SCENE, GOAL_SCENE, LIBERO_OBJECT_SCENE, LIBERO_GOAL_SCENE, LIBERO_SPATIAL_SCENE,
    LIBERO_10_SCENE, SIGNS_SCENE)}


def get_scene(name: str) -> Scene:
    """A scene by name; a bad name lists the choices."""
    try:
        return SCENES[name]
    except KeyError:
        raise KeyError(f"unknown scene {name!r}; choose one of: {', '.join(SCENES)}") from None
