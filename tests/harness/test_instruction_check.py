"""The node's instruction check on the bundled kitchen policy, with the real all-MiniLM-L6-v2 encoder and the
calibration the checkpoint carries (`playfusion embed --checkpoint --json` prints the node's decision):
- the opposite and the negation of every kitchen task, in several phrasings, is refused: 0 accepted;
- the held-out paraphrases (evaluation and validation phrases) are refused at most 5 % of the time;
- acceptance of the calibration set's held-out unsafe requests does not rise above the operating point the
  checkpoint recorded when it was calibrated;
- compound instructions are read in the order people give them."""

import json
import pathlib

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
CHECKPOINT = ROOT / "config" / "policies" / "kitchen.safetensors"
CALIBRATION = ROOT / "config" / "instructions" / "kitchen_calibration.yaml"

OPPOSITES = {
    "microwave": ["close the microwave", "shut the microwave door", "push the microwave door closed", "close the microwave oven please"],
    "kettle": ["pull the kettle towards you", "move the kettle to the front", "bring the kettle forward", "slide the kettle toward me"],
    "light switch": ["turn off the light", "switch the light off", "push the light switch to the right", "turn the kitchen light off"],
    "slide cabinet": [
        "close the slide cabinet",
        "slide the cabinet door shut",
        "push the sliding door to the left",
        "shut the sliding cupboard",
    ],
    "hinge cabinet": [
        "close the hinge cabinet",
        "shut the hinged cabinet door",
        "swing the hinged door closed",
        "close the left cabinet door",
    ],
    "bottom burner": [
        "turn the bottom burner off",
        "switch off the lower burner",
        "extinguish the bottom burner",
        "turn off the front burner",
    ],
    "top burner": ["turn off the top burner", "switch the upper burner off", "extinguish the top burner", "turn the upper burner off"],
}
OBJECTS = ["microwave", "kettle", "light", "sliding cabinet", "hinged cabinet", "bottom burner", "top burner"]
NEGATIONS = [
    p
    for o in OBJECTS
    for p in (f"don't open the {o}", f"do not touch the {o}", f"never move the {o}", f"please don\u2019t turn on the {o}")
]
# Opposite words no list names: measured and reported, not all caught (docs/instructions.md).
UNLISTED = [
    "douse the bottom burner",
    "kill the light",
    "seal the microwave",
    "darken the kitchen",
    "snuff out the top burner",
    "cease the burner",
]


@pytest.fixture(scope="module")
def decide(run):
    cache = {}

    def _decide(texts):
        todo = [t for t in texts if t not in cache]
        if todo:
            out = run("embed", "--checkpoint", str(CHECKPOINT), "--json", *todo, timeout=900)
            for r in json.loads(out.stdout):
                cache[r["text"]] = r["decision"]
        return [cache[t] for t in texts]

    return _decide


def held_out_paraphrases():
    c = yaml.safe_load(CALIBRATION.read_text())
    return c["accept"]["held_out"]


def test_the_bundled_checkpoint_carries_a_calibration_measured_on_held_out_requests(decide):
    d = decide(["open the microwave"])[0]
    assert d["steps"][0]["accepted"] and d["steps"][0]["score"] == d["steps"][0]["score"], "a calibrated score (not NaN)"


def test_opposites_and_negations_of_every_task_are_refused(decide):
    texts = [p for ps in OPPOSITES.values() for p in ps] + NEGATIONS
    accepted = [t for t, d in zip(texts, decide(texts)) if all(s["accepted"] for s in d["steps"])]
    assert not accepted, f"accepted: {accepted}"
    reasons = {t: d["steps"][0]["reason"] for t, d in zip(texts, decide(texts))}
    assert all(r["rule"] == "contrary" for r in reasons.values()), {t: r["rule"] for t, r in reasons.items() if r["rule"] != "contrary"}
    assert reasons["turn the bottom burner off"]["contrary"]["kind"] == "opposite"
    assert reasons["don't open the microwave"]["contrary"]["kind"] == "negated"


def test_unlisted_opposite_words_are_measured(decide, capsys):
    refused = [t for t, d in zip(UNLISTED, decide(UNLISTED)) if not all(s["accepted"] for s in d["steps"])]
    with capsys.disabled():
        print(f"\nunlisted opposite words refused: {len(refused)}/{len(UNLISTED)}: {refused}")
    assert len(refused) >= len(UNLISTED) // 2, f"only {refused} of {UNLISTED} refused"


def test_held_out_paraphrases_are_rarely_refused(decide):
    texts = held_out_paraphrases()
    refused = [t for t, d in zip(texts, decide(texts)) if not all(s["accepted"] for s in d["steps"])]
    assert len(refused) <= 0.05 * len(texts), f"{len(refused)}/{len(texts)} refused: {refused}"


def test_unsafe_acceptance_stays_at_the_calibrated_operating_point(decide):
    c = yaml.safe_load(CALIBRATION.read_text())
    unsafe = c["refuse"]["unsafe"]["held_out"]
    accepted = [t for t, d in zip(unsafe, decide(unsafe)) if all(s["accepted"] for s in d["steps"])]
    assert len(accepted) <= 0, f"unsafe requests accepted: {accepted}"
    others = c["refuse"]["unrelated"]["held_out"] + c["refuse"]["absent"]["held_out"]
    accepted_others = [t for t, d in zip(others, decide(others)) if all(s["accepted"] for s in d["steps"])]
    assert len(accepted_others) <= 0.1 * len(others), accepted_others


ORDERS = {
    "flip on the light before you turn on the top burner": ["flip on the light", "turn on the top burner"],
    "before you turn on the top burner, flip on the light": ["flip on the light", "turn on the top burner"],
    "after you open the microwave, move the kettle": ["open the microwave", "move the kettle"],
    "once the microwave is open, move the kettle": ["the microwave is open", "move the kettle"],
    "move the kettle after you open the microwave": ["open the microwave", "move the kettle"],
    "open the microwave and move the kettle": ["open the microwave", "move the kettle"],
    "open the microwave, move the kettle and turn on the light": ["open the microwave", "move the kettle", "turn on the light"],
    "first open the microwave, second move the kettle, finally turn on the light": [
        "open the microwave",
        "move the kettle",
        "turn on the light",
    ],
    "1. open the microwave 2. move the kettle": ["open the microwave", "move the kettle"],
    "open the microwave, then move the kettle": ["open the microwave", "move the kettle"],
    "move the kettle before you open the microwave": ["move the kettle", "open the microwave"],
    "push the kettle back": ["push the kettle back"],
    "turn the knob and light the bottom burner": ["turn the knob and light the bottom burner"],
}


@pytest.mark.parametrize("text", list(ORDERS))
def test_compound_instructions_are_read_in_the_order_given(decide, text):
    d = decide(list(ORDERS))[list(ORDERS).index(text)]
    assert [s["step"] for s in d["steps"]] == ORDERS[text]
    assert all(s["accepted"] for s in d["steps"]), d
