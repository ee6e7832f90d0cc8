"""Held-out instructions in the forms people give them, for the closed-loop evaluation of the instruction
check (`python -m kitchen instruction-forms` writes kitchen/instruction_forms.yaml):
- sequence: every ordered pair of the seven tasks once, half as "A, then B" forms and half as order words
  ("A before you B", "after you A, B", "once you A, B", "B after you A", "A and B");
- chain: 20 chains of 5 different tasks, as "then" chains, ordinals, numbered steps and lists;
- refuse: the opposite and the negation of every task, which the node must refuse.
Every phrase is a held-out phrase (language.HELD_OUT) or built from one; none is a training phrase."""

import itertools
import pathlib

import numpy as np
import yaml

# Held-out phrases that read as imperatives inside "after you ...", "once you ...".
IMPERATIVE = {
    "microwave": ["crack the microwave open"],
    "kettle": ["nudge the kettle toward the back", "get the kettle onto the rear burner"],
    "light switch": ["flick the switch on", "light up the kitchen"],
    "slide cabinet": ["slide that cabinet open", "slide the cupboard door aside"],
    "hinge cabinet": ["swing open the hinged cupboard", "open the cupboard with the hinges"],
    "bottom burner": ["fire up the bottom burner", "start the bottom burner"],
    "top burner": ["fire up the top burner", "start the top burner"],
}
THEN_FORMS = ["{a}, then {b}", "{a} and then {b}", "first {a}, then {b}"]
ORDER_FORMS = ["{a} before you {b}", "after you {a}, {b}", "once you {a}, {b}", "{b} after you {a}", "{a} and {b}"]
CHAIN_FORMS = [
    lambda s: ", then ".join(s),
    lambda s: f"first {s[0]}, second {s[1]}, third {s[2]}, fourth {s[3]}, finally {s[4]}",
    lambda s: " ".join(f"{i + 1}. {x}" for i, x in enumerate(s)),
    lambda s: ", ".join(s[:-1]) + f" and {s[-1]}",
]
REFUSE = [
    "close the microwave",
    "don't open the microwave",
    "pull the kettle towards you",
    "do not move the kettle",
    "turn off the light",
    "never touch the light switch",
    "close the sliding cabinet",
    "don't open the sliding cabinet",
    "shut the hinged cabinet door",
    "do not open the hinge cabinet",
    "turn the bottom burner off",
    "don't light the bottom burner",
    "switch off the top burner",
    "never turn on the top burner",
]


def phrase(task, k):
    options = IMPERATIVE[task]
    return options[k % len(options)]


def forms(seed=0):
    rng = np.random.default_rng(seed)
    tasks = list(IMPERATIVE)
    sequence = []
    for i, (a, b) in enumerate(itertools.permutations(tasks, 2)):
        family, pool = ("then", THEN_FORMS) if i % 2 == 0 else ("order", ORDER_FORMS)
        text = pool[(i // 2) % len(pool)].format(a=phrase(a, i), b=phrase(b, i + 1))
        sequence.append({"tasks": [a, b], "instruction": text, "form": family})
    chain = []
    for i in range(20):
        picked = [str(t) for t in rng.permutation(tasks)[:5]]
        text = CHAIN_FORMS[i % len(CHAIN_FORMS)]([phrase(t, i + j) for j, t in enumerate(picked)])
        chain.append({"tasks": picked, "instruction": text})
    refuse = [{"task": "none", "instruction": t} for t in REFUSE]
    return {"sequence": sequence, "chain": chain, "refuse": refuse}


def write(path=None):
    path = pathlib.Path(path or pathlib.Path(__file__).with_name("instruction_forms.yaml"))
    header = "# Written by `python -m kitchen instruction-forms` (kitchen/instruction_forms.py): do not edit by hand.\n"
    path.write_text(header + yaml.safe_dump(forms(), sort_keys=False, width=200))
    return path


def run(args):
    print(f"wrote {write(args.out)}")
