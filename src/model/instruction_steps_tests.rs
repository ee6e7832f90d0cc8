use super::{steps, steps_with, TaskMatch, TaskRecognizer};

/// Knows the kitchen's tasks by a word each; "the knob" and "the burner" alone are the top burner, and
/// the whole "turn the knob and light the burner" is the top burner too.
struct Kitchen;

impl TaskRecognizer for Kitchen {
    fn task(&self, phrase: &str) -> Option<TaskMatch> {
        let p = phrase.to_lowercase();
        let task = [
            ("microwave", "microwave"),
            ("kettle", "kettle"),
            ("burner", "top burner"),
            ("knob", "top burner"),
            ("light", "light switch"),
            ("lamp", "light switch"),
            ("sliding", "slide cabinet"),
            ("hinge", "hinge cabinet"),
        ]
        .iter()
        .find(|(word, _)| p.contains(word))?
        .1;
        let verbs = ["open", "opened", "move", "moving", "turn", "light", "slide", "push", "switch", "flip", "swing", "start", "twist"];
        let has_verb = p.split_whitespace().any(|w| verbs.contains(&w)) || p.contains(" is open") || p.contains("opening");
        has_verb.then(|| TaskMatch { task: task.to_string(), score: if p.contains(" and ") { 0.6 } else { 0.9 } })
    }
}

fn k(text: &str) -> Vec<String> {
    steps_with(text, &Kitchen)
}

const MW: &str = "open the microwave";
const KT: &str = "move the kettle";
const LT: &str = "turn on the light";

#[test]
fn then_forms_of_the_kitchen_play_split_with_or_without_a_recogniser() {
    for text in [
        "open the microwave and then move the kettle",
        "open the microwave, then move the kettle",
        "first open the microwave, then move the kettle",
        "open the microwave and after that move the kettle",
        "First open the microwave, and then move the kettle.",
        "open the microwave; afterwards move the kettle",
        "open the microwave, next move the kettle",
    ] {
        assert_eq!(steps(text), vec![MW, KT], "{text}");
        assert_eq!(k(text), vec![MW, KT], "{text}");
    }
}

#[test]
fn before_puts_the_left_side_first() {
    assert_eq!(k("open the microwave before you move the kettle"), vec![MW, "move the kettle"]);
    assert_eq!(k("open the microwave before moving the kettle"), vec![MW, "moving the kettle"]);
    assert_eq!(k("before you move the kettle, open the microwave"), vec![MW, KT]);
    assert_eq!(steps("flip on the light before you turn on the top burner"), vec!["flip on the light", "turn on the top burner"]);
}

#[test]
fn after_and_once_put_the_condition_first() {
    assert_eq!(k("after you open the microwave, move the kettle"), vec![MW, KT]);
    assert_eq!(k("once the microwave is open, move the kettle"), vec!["the microwave is open", KT]);
    assert_eq!(k("when the microwave is done, move the kettle"), vec!["the microwave", KT]);
    assert_eq!(k("move the kettle after you open the microwave"), vec![MW, KT]);
    assert_eq!(k("move the kettle once you have opened the microwave"), vec!["opened the microwave", KT]);
    assert_eq!(k("move the kettle after opening the microwave"), vec!["opening the microwave", KT]);
}

#[test]
fn reversed_order_words_give_reversed_steps() {
    assert_eq!(k("move the kettle before you open the microwave"), vec![KT, MW]);
    assert_eq!(k("open the microwave after you move the kettle"), vec![KT, MW]);
    assert_eq!(k("move the kettle, then open the microwave"), vec![KT, MW]);
}

#[test]
fn and_splits_only_between_two_different_tasks() {
    assert_eq!(k("open the microwave and move the kettle"), vec![MW, KT]);
    assert_eq!(k("turn the knob and light the burner"), vec!["turn the knob and light the burner"]);
    assert_eq!(steps("open the microwave and move the kettle"), vec!["open the microwave and move the kettle"]);
    // an item that is no task keeps the whole as one step
    assert_eq!(k("open the microwave and the oven"), vec!["open the microwave and the oven"]);
}

#[test]
fn lists_split_into_every_item() {
    assert_eq!(k("open the microwave, move the kettle and turn on the light"), vec![MW, KT, LT]);
    assert_eq!(k("open the microwave, move the kettle, and turn on the light"), vec![MW, KT, LT]);
    assert_eq!(
        steps("open the microwave, move the kettle, and turn on the light"),
        vec!["open the microwave, move the kettle, and turn on the light"]
    );
}

#[test]
fn ordinals_and_numbered_steps() {
    assert_eq!(k("first open the microwave, second move the kettle, finally turn on the light"), vec![MW, KT, LT]);
    assert_eq!(k("first, open the microwave; next, move the kettle; lastly, turn on the light"), vec![MW, KT, LT]);
    assert_eq!(steps("1. open the microwave 2. move the kettle 3. turn on the light"), vec![MW, KT, LT]);
    assert_eq!(steps("1) open the microwave, 2) move the kettle"), vec![MW, KT]);
    assert_eq!(steps("step 1: open the microwave step 2: move the kettle"), vec![MW, KT]);
}

#[test]
fn five_steps_in_a_row() {
    let text =
        "open the microwave, then move the kettle, then turn on the light, then open the sliding cabinet, then open the hinge cabinet";
    assert_eq!(k(text).len(), 5);
    assert_eq!(k(text)[4], "open the hinge cabinet");
}

#[test]
fn single_steps_stay_whole() {
    assert_eq!(steps("  open the microwave "), vec![MW]);
    assert_eq!(steps("first things first"), vec!["first things first"]);
    assert_eq!(steps("then"), vec!["then"]);
    assert_eq!(steps("step 1"), vec!["step 1"]);
    assert_eq!(k("put the kettle on the back burner"), vec!["put the kettle on the back burner"]);
    // "after" that is no order word: the right side is no task
    assert_eq!(k("turn on the light after dark"), vec!["turn on the light after dark"]);
}

#[test]
fn known_failure_modes_of_the_rules() {
    // a condition phrased as a state is passed on as the recogniser sees it: the node's check decides it
    assert_eq!(k("once the light is on, open the microwave"), vec!["the light is on", MW]);
    // a number that is not a step marker is kept
    assert_eq!(steps("move the kettle 2 cm back"), vec!["move the kettle 2 cm back"]);
}
