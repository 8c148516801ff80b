"""Gloss grammar -> command -> instruction: exhaustive tables, reachability, rejections."""

from __future__ import annotations

import itertools
import json

import pytest

from signvla.cli import main
from signvla.errors import InputError
from signvla.language.command import Command, Incomplete, Rejection, Translation
from signvla.language.grammar import GrammarTranslator, Translator, lex, translate, validate
from signvla.language.scenes import SCENES, get_scene
from signvla.language.spelling import (
    collapse_doubles,
    edit_distance,
    match_spelling,
    spelling_cost,
    tolerance,
)
from signvla.language.templates import render
from signvla.vocab import ALPHABET, COMMAND_SIGNS

# LIBERO-Object's instructions, ids 0..9, as PROTOCOLS.md section 4 lists them.
LIBERO_OBJECT = [
    "pick up the alphabet soup and place it in the basket",
    "pick up the cream cheese and place it in the basket",
    "pick up the salad dressing and place it in the basket",
    "pick up the bbq sauce and place it in the basket",
    "pick up the ketchup and place it in the basket",
    "pick up the tomato sauce and place it in the basket",
    "pick up the butter and place it in the basket",
    "pick up the milk and place it in the basket",
    "pick up the chocolate pudding and place it in the basket",
    "pick up the orange juice and place it in the basket",
]
GOAL = [
    "put the bowl on the plate", "put the cup in the box", "move the apple to the left",
    "put the ball in the basket", "put the apple in the bowl", "move the bottle to the right",
    "put the phone on the book", "put the cup on the plate", "put the book in the basket",
    "move the ball to the right",
]


def g(s: str) -> list[str]:
    return s.split()


def instr(scene: str, glosses: str, final: bool = True):
    r = translate(g(glosses), scene, final=final)
    return r.instruction if isinstance(r, Translation) else r


# ------------------------------------------------------------------------------ scenes


def test_scene_catalogs_hold_exactly_the_specified_tasks():
    assert [t.instruction for t in get_scene("object").tasks] == LIBERO_OBJECT
    assert [t.task_id for t in get_scene("object").tasks] == list(range(10))
    assert get_scene("object").object_names == (
        "alphabet soup", "cream cheese", "salad dressing", "bbq sauce", "ketchup",
        "tomato sauce", "butter", "milk", "chocolate pudding", "orange juice", "basket")
    assert [t.instruction for t in get_scene("goal").tasks] == GOAL
    assert set(get_scene("goal").object_names) == {
        "bowl", "plate", "cup", "box", "apple", "ball", "basket", "bottle", "phone", "book"}
    lg = get_scene("libero_goal")
    assert [t.task_id for t in lg.tasks] == list(range(10))
    assert [t.instruction for t in lg.tasks if t.command is None] == [
        "push the plate to the front of the stove"]


@pytest.mark.parametrize("name", [n for n, s in SCENES.items() if s.templated])
def test_templated_scene_strings_equal_the_templates(name):
    for t in get_scene(name).signable_tasks:
        assert render(t.command) == t.instruction


def test_scene_registry_lists_choices():
    with pytest.raises(KeyError, match="object, goal, libero_object, libero_goal, libero_spatial, libero_10, signs"):
        get_scene("kitchen")


def test_catalog_agrees_with_the_simulation_suites():
    suites = pytest.importorskip("signvla.sim.suites",
                                 reason="signvla.sim.suites (issue 6) is not in this checkout")
    for name in ("object", "goal"):
        specs = suites.get_suite(name)
        scene = get_scene(name)
        assert [s.instruction for s in specs] == [t.instruction for t in scene.tasks]
        assert [s.task_id for s in specs] == [t.task_id for t in scene.tasks]
        for spec, task in zip(specs, scene.tasks, strict=True):
            cmd = task.command
            assert cmd.object in spec.objects
            if cmd.target:
                assert cmd.target in spec.objects
            # Every object on the table can be named in the scene (distractors included).
            assert set(spec.objects) <= set(scene.object_names), spec.objects
            if hasattr(suites, "get_sim_task"):
                goal = suites.get_sim_task(name, spec.task_id).goal
                assert goal.object == cmd.object
                assert goal.target == cmd.target
                assert goal.direction == cmd.direction
                assert goal.relation == (cmd.relation or "move")


# ------------------------------------------------------------------------ exhaustive table

TABLE = [
    # scene, glosses, instruction
    ("object", "PICK BUTTER PUT IN BASKET", LIBERO_OBJECT[6]),
    ("object", "TAKE MILK PLACE BASKET", LIBERO_OBJECT[7]),
    ("object", "PICK CREAM CHEESE PLACE IN BASKET", LIBERO_OBJECT[1]),
    ("object", "PICK CREAM CHEESE BASKET", LIBERO_OBJECT[1]),
    ("object", "PICK CHEESE BASKET", LIBERO_OBJECT[1]),
    ("object", "TAKE TOMATO SAUCE PUT IN BASKET", LIBERO_OBJECT[5]),
    ("object", "PUT TOMATO SAUCE IN BASKET", LIBERO_OBJECT[5]),
    ("object", "PICK UP BUTTER PLACE IN BASKET", LIBERO_OBJECT[6]),
    ("object", "GIVE MILK BASKET", LIBERO_OBJECT[7]),
    ("object", "PICK B B Q SAUCE PUT IN BASKET", LIBERO_OBJECT[3]),
    ("object", "PICK B Q SAUCE BASKET", LIBERO_OBJECT[3]),
    ("object", "PICK B B Q BASKET", LIBERO_OBJECT[3]),
    ("object", "PICK K E T C H U P PUT IN BASKET", LIBERO_OBJECT[4]),
    ("object", "PICK O J PUT IN BASKET", LIBERO_OBJECT[9]),
    ("object", "PICK J U I C E BASKET", LIBERO_OBJECT[9]),
    ("object", "PICK S O U P BASKET", LIBERO_OBJECT[0]),
    ("object", "PICK A L P H A B E T S O U P BASKET", LIBERO_OBJECT[0]),
    ("object", "TAKE D R E S S I N G PLACE BASKET", LIBERO_OBJECT[2]),
    ("object", "TAKE P U D D I N G PLACE BASKET", LIBERO_OBJECT[8]),
    ("object", "TAKE C H O C O L A T E P U D D I N G PLACE BASKET", LIBERO_OBJECT[8]),
    ("object", "PICK M I L K BASKET", LIBERO_OBJECT[7]),
    ("object", "PICK IDLE BUTTER IDLE PUT IN BASKET", LIBERO_OBJECT[6]),
    ("object", "pick butter put in basket", LIBERO_OBJECT[6]),
    ("goal", "PUT BOWL ON PLATE", GOAL[0]),
    ("goal", "PUT BOWL PLATE", GOAL[0]),
    ("goal", "PLACE CUP IN BOX", GOAL[1]),
    ("goal", "MOVE APPLE LEFT", GOAL[2]),
    ("goal", "PICK BALL PUT IN BASKET", GOAL[3]),
    ("goal", "PUT APPLE BOWL", GOAL[4]),
    ("goal", "MOVE BOTTLE RIGHT", GOAL[5]),
    ("goal", "PUT PHONE ON BOOK", GOAL[6]),
    ("goal", "MOVE CUP ON PLATE", GOAL[7]),
    ("goal", "TAKE BOOK PLACE IN BASKET", GOAL[8]),
    ("goal", "MOVE BALL RIGHT", GOAL[9]),
    ("goal", "PUT P H O N E ON BOOK", GOAL[6]),
    ("libero_goal", "OPEN M I D D L E D R A W E R", "open the middle drawer of the cabinet"),
    ("libero_goal", "OPEN M I D D L E", "open the middle drawer of the cabinet"),
    ("libero_goal", "PUT BOWL ON S T O V E", "put the bowl on the stove"),
    ("libero_goal", "PUT BOTTLE ON C A B I N E T", "put the wine bottle on top of the cabinet"),
    ("libero_goal", "PUT BOWL IN T O P D R A W E R", "open the top drawer and put the bowl inside"),
    ("libero_goal", "PUT BOWL ON C A B I N E T", "put the bowl on top of the cabinet"),
    ("libero_goal", "PUT CREAM CHEESE IN BOWL", "put the cream cheese in the bowl"),
    ("libero_goal", "TURN ON S T O V E", "turn on the stove"),
    ("libero_goal", "TURN S T O V E ON", "turn on the stove"),
    ("libero_goal", "PUT BOWL ON PLATE", "put the bowl on the plate"),
    ("libero_goal", "PUT BOTTLE ON R A C K", "put the wine bottle on the rack"),
    ("signs", "PUT BUTTER IN BASKET", "put the butter in the basket"),
    ("signs", "PICK CREAM CHEESE PLACE ON PLATE", "pick up the cream cheese and place it on the plate"),
    ("signs", "MOVE CUP LEFT", "move the cup to the left"),
    ("signs", "MOVE TOMATO SAUCE UP", "move the tomato sauce up"),
    ("signs", "OPEN BOX", "open the box"),
]


@pytest.mark.parametrize("scene,glosses,expected", TABLE)
def test_table(scene, glosses, expected):
    r = translate(g(glosses), scene)
    assert isinstance(r, Translation), r
    assert r.instruction == expected
    assert r.scene == scene
    if not get_scene(scene).open_world:
        assert get_scene(scene).task(r.task_id).instruction == expected
        assert r.command == get_scene(scene).task(r.task_id).command


def test_translation_reports_how_it_read_the_signs():
    r = translate(g("PICK K E T C H U BASKET"), "object")
    assert any("KETCHU" in n and "ketchup" in n for n in r.notes)
    r = translate(g("PICK CHEESE BASKET"), "object")
    assert any("only cheese" in n for n in r.notes)
    d = translate(g("PICK BUTTER PUT IN BASKET"), "object").to_dict()
    assert d["command"] == {"action": "pick_place", "object": "butter", "target": "basket",
                            "relation": "in", "direction": None}
    assert d["task_id"] == 6 and d["status"] == "command" and d["source"] == "grammar"
    json.dumps(d)


# -------------------------------------------------------------------------- reachability


def _object_forms(scene, name: str) -> list[tuple[str, ...]]:
    """Ways to sign an object: its shortest signs, and fully fingerspelled."""
    forms = [scene.glosses_for(name)]
    spelled = tuple(ch for ch in name.upper() if ch.isalpha())
    if spelled not in forms:
        forms.append(spelled)
    return forms


def sequences_for(scene, cmd: Command) -> list[tuple[str, ...]]:
    """Every sign sequence the grammar defines for ``cmd`` (over both object forms)."""
    out = []
    objs = _object_forms(scene, cmd.object)
    if cmd.family == "place":
        rels = [(), (cmd.relation.upper(),)]
        for o, t in itertools.product(objs, _object_forms(scene, cmd.target)):
            # Two fingerspelled words in a row with no sign between them are one letter run
            # (one word): the grammar needs a sign between them, so those are left out.
            both_spelled = len(o[-1]) == 1 and len(t[0]) == 1
            for v, up, v2, rel in itertools.product(("PICK", "TAKE"), ((), ("UP",)),
                                                    ((), ("PUT",), ("PLACE",), ("GIVE",)), rels):
                if not (both_spelled and not v2 and not rel):
                    out.append((v, *up, *o, *v2, *rel, *t))
            for v, rel in itertools.product(("PUT", "PLACE", "GIVE", "MOVE"), rels):
                if not (both_spelled and not rel):
                    out.append((v, *o, *rel, *t))
    elif cmd.action == "move":
        out += [("MOVE", *o, cmd.direction.upper()) for o in objs]
    elif cmd.action == "turn_on":
        out += [("TURN", "ON", *o) for o in objs] + [("TURN", *o, "ON") for o in objs]
    elif cmd.action == "open":
        out += [("OPEN", *o) for o in objs]
    return out


@pytest.mark.parametrize("name", ["object", "goal", "libero_goal"])
def test_every_signable_instruction_is_reachable_and_every_prefix_is_incomplete(name):
    scene = get_scene(name)
    tr = GrammarTranslator(scene)
    n = 0
    for task in scene.signable_tasks:
        seqs = sequences_for(scene, task.command)
        assert seqs
        for seq in seqs:
            r = tr.translate(seq)
            assert isinstance(r, Translation), (seq, r)
            assert (r.task_id, r.instruction) == (task.task_id, task.instruction), seq
            # A live session must never reject a sequence on its way to a valid command.
            for k in range(1, len(seq)):
                p = tr.translate(seq[:k], final=False)
                assert not isinstance(p, Rejection), (seq[:k], p)
            n += 1
    assert n >= 10 * len(scene.signable_tasks)


def test_reachability_covers_every_task_of_object_and_goal():
    for name in ("object", "goal"):
        scene = get_scene(name)
        assert len(scene.signable_tasks) == len(scene.tasks) == 10


# ----------------------------------------------------------------------------- rejections

REJECT = [
    # scene, glosses, code, words the reason must contain
    ("object", "", "empty", ["no glosses"]),
    ("object", "IDLE IDLE", "empty", ["no glosses"]),
    ("object", "PICK FOO BASKET", "unknown_gloss", ["'FOO'", "gloss 2"]),
    ("object", "PICK BUTTER YES", "control", ["YES", "control sign"]),
    ("object", "STOP", "control", ["STOP"]),
    ("object", "BUTTER BASKET", "syntax", ["starts with an action", "BUTTER"]),
    ("object", "PICK BUTTER LEFT", "syntax", ["after 'PICK BUTTER'", "LEFT"]),
    ("object", "PICK BUTTER PUT IN BASKET BUTTER", "unknown_object", ["basket butter"]),
    ("object", "PICK IN BASKET", "syntax", ["the object", "IN"]),
    ("object", "PICK SAUCE BASKET", "ambiguous", ["bbq sauce", "tomato sauce"]),
    ("object", "PICK PHONE BASKET", "unknown_object", ["phone", "scene 'object'"]),
    ("object", "PICK TOMATO BASKET", "unknown_object", ["tomato", "only the start of 'tomato sauce'"]),
    ("object", "PICK CREAM PUT IN BASKET", "unknown_object", ["CREAM CHEESE"]),
    ("object", "PICK X Y Z Q BASKET", "unknown_object", ["XYZQ", "matches no object"]),
    ("object", "PICK BUTTER PUT ON BASKET", "no_task", ["puts the butter on the basket",
                                                        LIBERO_OBJECT[6]]),
    ("object", "PICK BASKET PUT IN BUTTER", "no_task", ["basket"]),
    ("object", "PICK BASKET PUT IN BASKET", "no_task", ["itself"]),
    ("object", "MOVE MILK LEFT", "no_task", ["moves the milk left"]),
    ("goal", "MOVE CUP LEFT", "no_task", ["moves the cup left", "put the cup in the box"]),
    ("goal", "PUT BOWL IN PLATE", "no_task", ["puts the bowl in the plate"]),
    ("goal", "PUT CREAM CHEESE IN BASKET", "unknown_object", ["cream cheese"]),
    ("goal", "OPEN BOX", "no_task", ["opens the box"]),
    ("goal", "PUT B O L IN BASKET", "ambiguous", ["ball", "bowl"]),
    ("libero_goal", "PUT BOWL IN D R A W E R", "ambiguous", ["middle drawer", "top drawer"]),
    ("signs", "PUT BUTTER BASKET", "ambiguous", ["IN or ON"]),
    ("signs", "PICK K E T C H U P BASKET", "unknown_object", ["KETCHUP"]),
]


@pytest.mark.parametrize("scene,glosses,code,words", REJECT)
def test_rejections_have_codes_and_reasons(scene, glosses, code, words):
    r = translate(g(glosses), scene)
    assert isinstance(r, Rejection), r
    assert r.code == code, r.reason
    for w in words:
        assert w in r.reason, (w, r.reason)
    assert r.to_dict()["status"] == "rejected"


def test_ambiguity_lists_candidates():
    r = translate(g("PICK SAUCE BASKET"), "object")
    assert r.candidates == ("bbq sauce", "tomato sauce")


def test_incomplete_says_what_comes_next():
    r = translate(g("PICK BUTTER"), "object")
    assert isinstance(r, Incomplete) and "target" in r.expecting
    r = translate(g("MOVE APPLE"), "goal")
    assert isinstance(r, Incomplete) and "direction" in r.expecting
    r = translate(g("PICK CREAM"), "object", final=False)
    assert isinstance(r, Incomplete) and "more of the object's name" in r.expecting
    assert isinstance(translate([], "object", final=False), Incomplete)


def test_live_reading_waits_for_the_end_of_a_spelled_word():
    seq = g("TURN ON S T O V E")
    assert isinstance(translate(seq, "libero_goal", final=False), Incomplete)
    assert translate(seq, "libero_goal", final=True).instruction == "turn on the stove"
    # An unfinished spelled word is not rejected while the sequence can still grow.
    assert isinstance(translate(g("PUT BOWL ON S T"), "libero_goal", final=False), Incomplete)
    assert isinstance(translate(g("PUT BOWL ON S T"), "libero_goal", final=True), Rejection)


def test_lexer_groups_letters_into_words():
    toks, bad = lex(g("PICK B B Q SAUCE IN BASKET"))
    assert bad is None
    assert [(t.kind, t.value, t.spelled) for t in toks] == [
        ("verb", "PICK", False), ("noun", "bbq", True), ("noun", "sauce", False),
        ("rel", "in", False), ("noun", "basket", False)]


def test_a_word_sign_committed_twice_in_a_row_counts_once_but_letters_do_not():
    toks, bad = lex(g("PICK PICK MILK MILK PUT IN IN BASKET"))
    assert bad is None
    assert [t.value for t in toks] == ["PICK", "milk", "PUT", "in", "basket"]
    assert [t.value for t in lex(g("PICK B B Q"))[0]] == ["PICK", "bbq"]
    # Only adjacent repeats: a sign that comes back later is a new word.
    assert [t.value for t in lex(g("PUT BOWL ON PLATE PUT"))[0]] == [
        "PUT", "bowl", "on", "plate", "PUT"]
    assert translate(g("PICK MILK MILK PUT IN BASKET"), "object").instruction == \
        LIBERO_OBJECT[7]


def test_grammar_translator_is_a_translator():
    assert isinstance(GrammarTranslator("goal"), Translator)


def test_validate_rejects_commands_outside_the_scene():
    scene = get_scene("goal")
    assert isinstance(validate(Command("put", "bowl", "plate", "on"), scene), Translation)
    r = validate(Command("put", "milk", "plate", "on"), scene)
    assert r.code == "unknown_object" and "milk" in r.reason


@pytest.mark.parametrize("d,msg", [
    ({"action": "fly", "object": "cup"}, "unknown action"),
    ({"action": "put", "object": "cup"}, "needs a target"),
    ({"action": "put", "object": "cup", "target": "box", "relation": "under"}, "unknown relation"),
    ({"action": "move", "object": "cup", "direction": "north"}, "unknown direction"),
    ({"action": "move", "object": "cup", "target": "box", "direction": "left"}, "no target"),
    ({"action": "open", "object": "box", "target": "cup"}, "only an object"),
    ({"action": "put", "object": "cup", "target": "box", "colour": "red"}, "unexpected"),
    ({"object": "cup"}, "needs 'action'"),
    ({"action": "put", "object": ["cup"], "target": "box"}, "strings"),
])
def test_command_catalog_is_closed(d, msg):
    with pytest.raises(ValueError, match=msg):
        Command.from_dict(d)


# --------------------------------------------------------------------------- spelling


def test_spelling_primitives():
    assert collapse_doubles("dressing") == "dresing"
    assert edit_distance("milk", "milk") == 0
    assert edit_distance("mlk", "milk") == 1
    assert edit_distance("mikl", "milk") == 2  # a swap is two edits
    assert spelling_cost("ketchup", "ketchup") == 0
    assert spelling_cost("ketchyp", "ketchup") == 1  # wrong letter
    assert spelling_cost("ketchp", "ketchup") == 1  # missing letter
    assert spelling_cost("kettchup", "ketchup") == 1  # extra letter
    assert spelling_cost("ketcup", "ketchup") == 1
    assert spelling_cost("kecup", "ketchup") is None  # two errors in a 7-letter word
    assert spelling_cost("alphabtsou", "alphabetsoup") == 2  # 12 letters tolerate two
    assert spelling_cost("alphbtsou", "alphabetsoup") is None  # three do not
    assert [tolerance(w) for w in ("oj", "box", "milk", "ketchup", "orangejuice")] == [0, 0, 1, 1, 2]
    assert spelling_cost("bq", "bbq") == 0  # doubles may be signed once
    assert spelling_cost("bbx", "bbq") is None  # short words: exact only
    assert spelling_cost("o", "oj") is None


@pytest.mark.parametrize("spelled,scene,expected", [
    ("ketchup", "object", ("ketchup",)),
    ("ketchap", "object", ("ketchup",)),
    ("ketcup", "object", ("ketchup",)),
    ("dresing", "object", ("dressing",)),
    ("oj", "object", ("oj",)),
    ("bbqsauce", "object", ("bbq", "sauce")),
    ("alphabetsoup", "object", ("alphabet", "soup")),
    ("alphabetsoop", "object", ("alphabet", "soup")),
    ("alphabtsou", "object", ("alphabet", "soup")),
    ("chocolatpuding", "object", ("chocolate", "pudding")),
    ("stove", "libero_goal", ("stove",)),
    ("stov", "libero_goal", ("stove",)),
    ("topdrawer", "libero_goal", ("top", "drawer")),
])
def test_spelling_matches(spelled, scene, expected):
    m = match_spelling(spelled, get_scene(scene))
    assert m.words == expected


@pytest.mark.parametrize("spelled,scene", [("bol", "goal"), ("bowk", "goal")])
def test_spelling_ties_are_ambiguous(spelled, scene):
    m = match_spelling(spelled, get_scene(scene))
    assert m.words is None and m.ambiguous


@pytest.mark.parametrize("spelled", ["mikl", "xyz", "ketchupxx", "o"])
def test_spelling_beyond_tolerance_matches_nothing(spelled):
    m = match_spelling(spelled, get_scene("object"))
    assert m.words is None and not m.ambiguous


def test_every_object_can_be_fingerspelled_with_one_wrong_letter():
    for name in ("object", "goal"):
        scene = get_scene(name)
        for obj in scene.objects:
            word = "".join(obj.words)
            if len(word) < 4:
                continue
            i = len(word) // 2
            wrong = word[:i] + ("x" if word[i] != "x" else "y") + word[i + 1:]
            m = match_spelling(wrong, scene)
            assert m.words == obj.words or m.ambiguous, (word, wrong, m)


def test_every_gloss_of_the_vocabulary_lexes():
    for gloss in (*COMMAND_SIGNS, *ALPHABET):
        toks, bad = lex([gloss])
        assert bad is None or bad.code == "control", gloss


# ---------------------------------------------------------------------------------- CLI


def test_cli_translate_json(capsys):
    code = main(["translate", "--json", "PICK", "BUTTER", "PUT", "IN", "BASKET"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["instruction"] == LIBERO_OBJECT[6] and out["task_id"] == 6


def test_cli_translate_scene_and_quoted_sequence(capsys):
    code = main(["translate", "--json", "--scene", "goal", "MOVE CUP LEFT"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["status"] == "rejected" and out["code"] == "no_task"
    code = main(["translate", "--json", "--scene", "goal", "PUT,BOWL,ON,PLATE"])
    assert code == 0 and json.loads(capsys.readouterr().out)["instruction"] == GOAL[0]


def test_cli_translate_partial_and_errors(capsys):
    code = main(["translate", "--json", "--partial", "--scene", "libero_goal",
                 "TURN", "ON", "S", "T", "O", "V", "E"])
    assert code == 1 and json.loads(capsys.readouterr().out)["status"] == "incomplete"
    code = main(["translate", "--json", "--scene", "kitchen", "PICK"])
    cap = capsys.readouterr()
    assert code == 1 and "unknown scene 'kitchen'" in cap.err
    code = main(["translate"])
    assert code == 1 and "give the glosses" in capsys.readouterr().err
    code = main(["translate", "--llm", "ftp://x", "PICK"])
    assert code == 1 and "http(s) URL" in capsys.readouterr().err


def test_cli_list_scenes(capsys):
    code = main(["translate", "--json", "--list-scenes"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    names = [s["name"] for s in out["scenes"]]
    assert names == list(SCENES)
    obj = out["scenes"][0]
    ketchup = [o for o in obj["objects"] if o["name"] == "ketchup"][0]
    assert ketchup["glosses"] == list("KETCHUP")
    cc = [o for o in obj["objects"] if o["name"] == "cream cheese"][0]
    assert cc["glosses"] == ["CREAM", "CHEESE"]


# -- the real LIBERO suites' scenes ----------------------------------------------------------
@pytest.mark.parametrize("scene_name", ["object", "goal", "libero_object", "libero_goal",
                                        "libero_spatial", "libero_10"])
def test_every_signable_task_round_trips_through_its_canonical_signs(scene_name):
    """Exhaustive over each scene: the canonical sign sequence of every signable task
    translates back to exactly that task's instruction string."""
    from signvla.language.grammar import task_glosses, translate
    from signvla.language.scenes import get_scene

    scene = get_scene(scene_name)
    assert scene.signable_tasks
    for t in scene.signable_tasks:
        r = translate(task_glosses(scene_name, t.task_id), scene)
        assert getattr(r, "instruction", None) == t.instruction and r.task_id == t.task_id, r
    for t in scene.tasks:
        if t.command is None:
            with pytest.raises(InputError, match="cannot be signed"):
                task_glosses(scene_name, t.task_id)


@pytest.mark.parametrize("suite", ["libero_object", "libero_goal", "libero_spatial", "libero_10"])
def test_libero_scenes_are_libero_own_task_lists(suite):
    """The scenes' task ids and strings are the installed LIBERO's ``task.language``."""
    from signvla.language.scenes import get_scene

    libero = pytest.importorskip("signvla.sim.libero", reason="needs the sim stage")
    if not libero.libero_available():
        pytest.skip("real LIBERO is not installed (extra 'libero')")
    specs = libero.libero_task_specs(suite)
    scene = get_scene(suite)
    assert [(t.task_id, t.instruction) for t in scene.tasks] == \
        [(s.task_id, s.instruction) for s in specs]


def test_libero_spatial_names_the_bowl_by_where_it_stands():
    from signvla.language.grammar import translate

    r = translate(["PICK", "BOWL", "ON", "S", "T", "O", "V", "E", "PUT", "ON", "PLATE"], "libero_spatial")
    assert r.instruction == "pick up the black bowl on the stove and place it on the plate"
    assert r.task_id == 7
    # the bowl alone is ambiguous; the locative is never read as the destination
    r = translate(["PICK", "BOWL", "PUT", "ON", "PLATE"], "libero_spatial")
    assert isinstance(r, Rejection) and r.code == "ambiguous"
    r = translate(["PICK", "BOWL", "ON", "S", "T", "O", "V", "E"], "libero_spatial")
    assert isinstance(r, Rejection | Incomplete) and not hasattr(r, "instruction")
    # a live session waits for the rest
    assert isinstance(translate(["PICK", "BOWL", "ON"], "libero_spatial", final=False), Incomplete)
    assert isinstance(translate(["PICK", "BOWL", "ON", "R", "A", "M"], "libero_spatial", final=False),
                      Incomplete)
    # an unsignable task says why
    from signvla.language.scenes import get_scene

    assert "next to" in get_scene("libero_spatial").task(1).unsignable
    # the tabletop grammar is unchanged: the plain pick rule still reads a destination
    assert translate(["PICK", "BUTTER", "PUT", "IN", "BASKET"], "object").task_id == 6
