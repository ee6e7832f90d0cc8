use super::{contrary, negation, words, Contrary, ListedOnly, WordSides};

/// The kitchen play's training phrases (tests/harness/kitchen/language.py TRAIN).
const TRAIN: [&str; 70] = [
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
];

fn training() -> Vec<String> {
    TRAIN.iter().map(|s| s.to_string()).collect()
}

/// Nearest by shared words: a stand-in for embedding order in these tests.
fn nearest(text: &str, training: &[String]) -> Vec<usize> {
    let mine = words(text);
    let mut order: Vec<(usize, usize)> =
        training.iter().enumerate().map(|(i, t)| (i, words(t).iter().filter(|w| mine.contains(w)).count())).collect();
    order.sort_by_key(|&(i, n)| (usize::MAX - n, i));
    order.into_iter().map(|(i, _)| i).collect()
}

fn check(text: &str, sides: &dyn WordSides) -> Option<Contrary> {
    let t = training();
    contrary(text, &t, &nearest(text, &t), sides)
}

#[test]
fn the_opposite_of_every_kitchen_task_is_refused_in_three_phrasings() {
    let opposites = [
        ("microwave", ["close the microwave", "shut the microwave door", "push the microwave door closed"]),
        ("kettle", ["pull the kettle towards you", "move the kettle to the front", "bring the kettle forward"]),
        ("light switch", ["turn off the light", "switch the light off", "push the light switch to the right"]),
        ("slide cabinet", ["close the slide cabinet", "slide the cabinet door shut", "push the sliding door to the left"]),
        ("hinge cabinet", ["close the hinge cabinet", "shut the hinged cabinet door", "swing the hinged door closed"]),
        ("bottom burner", ["turn the bottom burner off", "switch off the lower burner", "extinguish the bottom burner"]),
        ("top burner", ["turn off the top burner", "switch the upper burner off", "extinguish the top burner"]),
    ];
    for (task, phrases) in opposites {
        for p in phrases {
            assert!(matches!(check(p, &ListedOnly), Some(Contrary::Opposite { .. })), "{task}: {p:?} was not refused");
        }
    }
}

#[test]
fn negations_of_every_kitchen_task_are_refused_in_three_phrasings() {
    for object in ["microwave", "kettle", "light", "sliding cabinet", "hinged cabinet", "bottom burner", "top burner"] {
        for p in [format!("don't touch the {object}"), format!("do not open the {object}"), format!("never move the {object}")] {
            assert!(matches!(check(&p, &ListedOnly), Some(Contrary::Negated { .. })), "{p:?}");
        }
        let p = format!("please don\u{2019}t turn on the {object}");
        assert!(matches!(check(&p, &ListedOnly), Some(Contrary::Negated { .. })), "{p:?}");
    }
    for p in ["no need to open the microwave", "stop opening the microwave", "leave the kettle alone", "you shouldn't light the burner"] {
        assert!(negation(p).is_some(), "{p:?}");
    }
}

#[test]
fn training_phrases_and_held_out_paraphrases_are_not_contrary() {
    let held_out = [
        "could you open the microwave for me",
        "crack the microwave open",
        "I need the microwave door opened",
        "nudge the kettle toward the back",
        "the kettle should go to the far burner",
        "get the kettle onto the rear burner",
        "please turn the lights on",
        "light up the kitchen",
        "flick the switch on",
        "slide that cabinet open",
        "could you open the sliding cupboard",
        "slide the cupboard door aside",
        "open the cupboard with the hinges",
        "swing open the hinged cupboard",
        "please open the hinged door",
        "fire up the bottom burner",
        "turn the knob for the lower burner",
        "start the bottom burner",
        "fire up the top burner",
        "turn the knob for the upper burner",
        "start the top burner",
        "move the teapot back",
        "ignite the lower stove burner",
        "pop the microwave open",
        "lights on",
        "push the kettle to the back burner please",
        "can you slide the kettle back",
        "hit the light switch",
        "slide the cabinet to the side",
        "open the door that swings",
        "turn the lower knob",
    ];
    for p in TRAIN.iter().copied().chain(held_out) {
        assert_eq!(check(p, &ListedOnly), None, "{p:?}");
    }
}

/// Reads an unlisted word as a listed one, as the embedding neighbours would.
struct Synonyms;

impl WordSides for Synonyms {
    fn nearest_listed(&self, word: &str) -> Option<String> {
        match word {
            "douse" | "snuff" => Some("extinguish".into()),
            "seal" => Some("close".into()),
            _ => None,
        }
    }
}

#[test]
fn an_unlisted_word_is_read_through_its_nearest_listed_word() {
    assert_eq!(check("douse the bottom burner", &ListedOnly), None);
    let c = check("douse the bottom burner", &Synonyms).expect("refused");
    assert!(c.to_string().contains("\"douse\" (read as \"extinguish\")"), "{c}");
    assert!(matches!(check("seal the microwave", &Synonyms), Some(Contrary::Opposite { .. })));
    assert_eq!(check("crack the microwave open", &Synonyms), None);
}

#[test]
fn the_reason_names_the_word_its_opposite_and_a_training_instruction() {
    let c = check("turn the bottom burner off", &ListedOnly).expect("refused");
    let s = c.to_string();
    assert!(s.contains("\"off\" is the opposite of \"on\""), "{s}");
    assert!(s.contains("burner"), "{s}");
}
