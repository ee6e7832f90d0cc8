//! A compound instruction as the steps it names, in the order they are to run. Sentence embeddings such
//! as all-MiniLM-L6-v2 barely encode word order ("A, then B" and "B, then A" land on nearly the same
//! vector), so the node splits the text and executes one step at a time (instruction_plan.rs).
//!
//! The forms read, with the order they give (A runs first):
//! - connectives: "A then B", "A, and then B", "A and after that B", "A; afterwards B", "A, next B";
//! - ordinals: "first A, second B, third C, finally D" (also "lastly", "next");
//! - numbered steps: "1. A 2. B", "1) A, 2) B", "step 1: A step 2: B";
//! - "A before B", "before B, A", "after A, B", "once A, B", "when A is done, B", "B after A", "B once A";
//! - lists: "A and B", "A, B and C", "A, B, and C", but only where every item is a task of its own
//!   ([`TaskRecognizer`]): "turn the knob and light the burner" stays one step when the whole phrase is one
//!   task, or when its parts are the same task.
//!
//! Without a recogniser, "and" and commas never split, and "before", "after" and "once" inside a phrase
//! split only between two sides of at least two words each. With one, both sides must be tasks.

/// Whether a phrase names one task the policy knows, and which.
pub trait TaskRecognizer {
    /// The task `phrase` names and how sure the recogniser is (higher is surer); None: not a task.
    fn task(&self, phrase: &str) -> Option<TaskMatch>;
    /// False for a recogniser that knows no task (then only the text's form decides a split).
    fn knows_tasks(&self) -> bool {
        true
    }
}

/// A phrase recognised as one task.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskMatch {
    /// Names the task: two phrases with the same key are the same task.
    pub task: String,
    pub score: f64,
}

/// No knowledge of tasks: lists are never split.
pub struct NoRecognizer;

impl TaskRecognizer for NoRecognizer {
    fn task(&self, _phrase: &str) -> Option<TaskMatch> {
        None
    }
    fn knows_tasks(&self) -> bool {
        false
    }
}

/// Between steps, in the order given; longest first so ", and then" is not cut at ", ".
const SEQUENCE: [&str; 25] = [
    ", and after that ",
    " and after that ",
    ", after that ",
    " after that ",
    ", and afterwards ",
    " and afterwards ",
    ", afterwards ",
    "; afterwards ",
    ", and then ",
    " and then ",
    ", then ",
    "; then ",
    " then ",
    ", and finally ",
    " and finally ",
    ", finally ",
    ", lastly ",
    ", next ",
    "; next ",
    ", second ",
    ", third ",
    ", fourth ",
    ", fifth ",
    ", and lastly ",
    "; ",
];
/// Words that only announce a step's place.
const LEADING: [&str; 14] = [
    "first of all ",
    "first ",
    "firstly ",
    "second ",
    "secondly ",
    "third ",
    "thirdly ",
    "fourth ",
    "fifth ",
    "next ",
    "then ",
    "finally ",
    "lastly ",
    "and ",
];

/// The steps of `instruction` with no knowledge of tasks (lists stay whole).
pub fn steps(instruction: &str) -> Vec<String> {
    steps_with(instruction, &NoRecognizer)
}

/// The steps of `instruction`, trimmed, in the order they are to run; a single-step instruction gives
/// itself (trimmed).
pub fn steps_with(instruction: &str, tasks: &dyn TaskRecognizer) -> Vec<String> {
    let text = instruction.trim();
    let out: Vec<String> = numbered(text)
        .iter()
        .flat_map(|part| split_on(part, &SEQUENCE))
        .flat_map(|part| ordered(&part, tasks))
        .flat_map(|part| list(&part, tasks))
        .map(|s| clean(&s))
        .filter(|s| !s.is_empty())
        .collect();
    if out.len() <= 1 {
        return vec![text.to_string()];
    }
    out
}

/// "1. A 2. B" or "step 1: A step 2: B" as [A, B]; anything else as itself.
fn numbered(text: &str) -> Vec<String> {
    let words: Vec<&str> = text.split_whitespace().collect();
    let is_marker = |i: usize| -> bool {
        let w = words[i].to_ascii_lowercase();
        let digits = w.trim_end_matches(['.', ')', ':']);
        let numbered = digits.len() < w.len() && !digits.is_empty() && digits.chars().all(|c| c.is_ascii_digit());
        numbered || (w == "step" && i + 1 < words.len() && words[i + 1].trim_end_matches([':', '.']).chars().all(|c| c.is_ascii_digit()))
    };
    let starts: Vec<usize> = (0..words.len()).filter(|&i| is_marker(i) && (i == 0 || !words[i - 1].eq_ignore_ascii_case("step"))).collect();
    if starts.len() < 2 || starts[0] != 0 {
        return vec![text.to_string()];
    }
    let mut out = Vec::new();
    for (k, &s) in starts.iter().enumerate() {
        let end = starts.get(k + 1).copied().unwrap_or(words.len());
        let skip = if words[s].eq_ignore_ascii_case("step") { 2 } else { 1 };
        out.push(words[(s + skip).min(end)..end].join(" "));
    }
    out
}

/// Splits at every occurrence of any separator, leftmost first, the longest at one position.
fn split_on(text: &str, separators: &[&str]) -> Vec<String> {
    let mut rest = text.to_string();
    let mut out = Vec::new();
    loop {
        let lower = rest.to_ascii_lowercase();
        let cut = separators.iter().filter_map(|c| lower.find(c).map(|i| (i, c.len()))).min_by_key(|&(i, len)| (i, usize::MAX - len));
        match cut {
            Some((i, len)) if i > 0 => {
                out.push(rest[..i].to_string());
                rest = rest[i + len..].to_string();
            }
            _ => {
                out.push(rest);
                return out;
            }
        }
    }
}

/// "before B, A" / "after A, B" / "once A, B" / "when A is done, B" at the start, and "A before B" /
/// "B after A" / "B once A" inside, as the steps in the order they run.
fn ordered(part: &str, tasks: &dyn TaskRecognizer) -> Vec<String> {
    let p = clean(part);
    let lower = p.to_ascii_lowercase();
    for (lead, condition_first) in [("before ", false), ("after ", true), ("once ", true), ("when ", true), ("as soon as ", true)] {
        if let (true, Some(comma)) = (lower.starts_with(lead), lower.find(',')) {
            let condition = condition_text(&p[lead.len()..comma]);
            let main = p[comma + 1..].to_string();
            let (a, b) = if condition_first { (condition, main) } else { (main, condition) };
            return [ordered(&a, tasks), ordered(&b, tasks)].concat();
        }
    }
    for (word, left_first) in [(" before ", true), (" after ", false), (" once ", false), (" as soon as ", false)] {
        if let Some(i) = lower.find(word) {
            let (left, right) = (p[..i].to_string(), condition_text(&p[i + word.len()..]));
            if both_steps(&left, &right, tasks) {
                let (a, b) = if left_first { (left, right) } else { (right, left) };
                return [ordered(&a, tasks), ordered(&b, tasks)].concat();
            }
        }
    }
    vec![p]
}

/// A condition clause as the step it names: "you open the microwave" and "the microwave is open" read
/// as "open the microwave" is the recogniser's business; here only the filler is dropped.
fn condition_text(s: &str) -> String {
    let mut t = clean(s);
    for filler in ["you have ", "you've ", "you ", "that's done ", "that is done "] {
        if t.to_ascii_lowercase().starts_with(filler) {
            t = t[filler.len()..].to_string();
        }
    }
    for tail in [" is done", " is finished", " is complete", " are done"] {
        if t.to_ascii_lowercase().ends_with(tail) {
            t.truncate(t.len() - tail.len());
        }
    }
    t.trim().to_string()
}

/// Whether two sides of "before"/"after"/"once" are each a step: with a recogniser, both are tasks;
/// without one, both are at least two words.
fn both_steps(a: &str, b: &str, tasks: &dyn TaskRecognizer) -> bool {
    if tasks.knows_tasks() {
        tasks.task(a).is_some() && tasks.task(b).is_some()
    } else {
        a.split_whitespace().count() >= 2 && b.split_whitespace().count() >= 2
    }
}

/// "A and B", "A, B and C", "A, B, and C": split only when every item is a task, the items are not all
/// the same task, and the whole is not a surer single task than its weakest item.
fn list(part: &str, tasks: &dyn TaskRecognizer) -> Vec<String> {
    let items: Vec<String> = split_on(part, &[", and ", " and ", ", "]).into_iter().map(|s| clean(&s)).filter(|s| !s.is_empty()).collect();
    if items.len() < 2 {
        return vec![part.to_string()];
    }
    let matches: Option<Vec<TaskMatch>> = items.iter().map(|i| tasks.task(i)).collect();
    let Some(matches) = matches else { return vec![part.to_string()] };
    let distinct = matches.iter().any(|m| m.task != matches[0].task);
    let weakest = matches.iter().map(|m| m.score).fold(f64::INFINITY, f64::min);
    let whole_surer = tasks.task(part).is_some_and(|w| w.score >= weakest);
    if distinct && !whole_surer {
        items
    } else {
        vec![part.to_string()]
    }
}

fn clean(step: &str) -> String {
    let mut s = step.trim().trim_end_matches(['.', ',', ';', '!']).trim().to_string();
    loop {
        let lower = s.to_ascii_lowercase();
        let Some(lead) = LEADING.iter().find(|l| lower.starts_with(*l) || lower.starts_with(&l.replace(' ', ", "))) else { break };
        let len = if lower.starts_with(lead) { lead.len() } else { lead.len() + 1 };
        let rest = s[len..].trim().to_string();
        if rest.is_empty() {
            break;
        }
        s = rest;
    }
    s.trim().trim_end_matches(['.', ',', ';', '!']).trim().to_string()
}

#[cfg(test)]
#[path = "instruction_steps_tests.rs"]
mod tests;
