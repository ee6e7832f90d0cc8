"""Instructions for the kitchen tasks: for each task, training paraphrase templates (used in the
hindsight annotations of generated play) and held-out paraphrases that never appear in any training
annotation (the evaluation set, as the paper's unseen instructions). Compound instructions join two
training phrases for consecutive tasks (Kitchen B's training data)."""

TRAIN = {
    "microwave": [
        "open the microwave",
        "open the microwave door",
        "pull the microwave open",
        "swing the microwave door open",
        "get the microwave open",
        "open up the microwave",
        "pull open the door of the microwave",
        "open the microwave oven",
        "pull the microwave door towards you",
        "make the microwave open",
    ],
    "kettle": [
        "move the kettle",
        "push the kettle back",
        "slide the kettle to the back burner",
        "move the kettle to the top burner",
        "shift the kettle backwards",
        "push the kettle to the back of the stove",
        "put the kettle on the back burner",
        "slide the kettle away from you",
        "move the kettle further back",
        "relocate the kettle to the rear burner",
    ],
    "light switch": [
        "turn on the light",
        "flip the light switch",
        "switch on the light",
        "turn the light switch on",
        "push the light switch to the left",
        "move the light switch",
        "toggle the light switch",
        "slide the light switch over",
        "turn on the kitchen light",
        "put the light on",
    ],
    "slide cabinet": [
        "open the slide cabinet",
        "slide the cabinet door open",
        "slide open the cabinet",
        "open the sliding cabinet",
        "push the sliding door to the right",
        "slide the cabinet door to the right",
        "open the sliding door of the cabinet",
        "move the sliding cabinet door",
        "slide the upper cabinet open",
        "get the sliding cabinet open",
    ],
    "hinge cabinet": [
        "open the hinge cabinet",
        "open the hinged cabinet door",
        "swing the cabinet door open",
        "pull the hinged door open",
        "open the cabinet on the left",
        "open the left cabinet door",
        "pull open the hinged cabinet",
        "open the swinging cabinet door",
        "get the hinge cabinet open",
        "open up the hinged cabinet",
    ],
    "bottom burner": [
        "turn on the bottom burner",
        "twist the bottom knob",
        "switch on the bottom burner",
        "turn the lower stove knob",
        "rotate the bottom burner knob",
        "light the bottom burner",
        "turn the bottom knob of the stove",
        "switch on the lower burner",
        "twist the lower knob",
        "turn on the front burner",
    ],
    "top burner": [
        "turn on the top burner",
        "twist the top knob",
        "switch on the top burner",
        "turn the upper stove knob",
        "rotate the top burner knob",
        "light the top burner",
        "turn the top knob of the stove",
        "switch on the upper burner",
        "twist the upper knob",
        "turn on the back burner knob",
    ],
}

HELD_OUT = {
    "microwave": ["could you open the microwave for me", "crack the microwave open", "I need the microwave door opened"],
    "kettle": ["nudge the kettle toward the back", "the kettle should go to the far burner", "get the kettle onto the rear burner"],
    "light switch": ["please turn the lights on", "light up the kitchen", "flick the switch on"],
    "slide cabinet": ["slide that cabinet open", "could you open the sliding cupboard", "slide the cupboard door aside"],
    "hinge cabinet": ["open the cupboard with the hinges", "swing open the hinged cupboard", "please open the hinged door"],
    "bottom burner": ["fire up the bottom burner", "turn the knob for the lower burner", "start the bottom burner"],
    "top burner": ["fire up the top burner", "turn the knob for the upper burner", "start the top burner"],
}

COMPOUND = ["{a} and then {b}", "{a}, then {b}", "first {a}, then {b}", "{a} and after that {b}"]


def compound(a, b, rng):
    return COMPOUND[rng.integers(len(COMPOUND))].format(a=a, b=b)


def check_disjoint():
    """Held-out phrases are not training phrases (also checked by the tests)."""
    train = {p for v in TRAIN.values() for p in v}
    return [p for v in HELD_OUT.values() for p in v if p in train]
