//! Instructions that ask for the contrary of what the policy learned, or for nothing: negations ("don't
//! open the microwave") and opposites ("turn the bottom burner off" to a policy that only learned to turn
//! it on). Sentence embeddings barely encode either: all-MiniLM-L6-v2 puts "turn the bottom burner off" at
//! cosine 0.93 from "turn on the bottom burner", so a similarity threshold cannot refuse them. This check
//! reads the words instead.
//!
//! An instruction is the opposite of what the policy learned for an object when one of its action words
//! (open/close, on/off, push/pull, in/out, towards/away, ...: [`OPPOSITES`]) has its opposite in the
//! training instructions of that object and never appears in them itself. The object's training
//! instructions are those that share a content word with the instruction, plus its nearest ones.
//! A word outside the lists ("douse", "seal") takes the side of the listed word nearest to it in
//! all-MiniLM-L6-v2 space when that word is clearly nearer than every word of the other side
//! ([`WordSides`]).

use std::collections::HashSet;

/// Pairs of word sets with opposite meaning for an action. A word on one side is the opposite of every
/// word on the other.
pub const OPPOSITES: [(&[&str], &[&str]); 9] = [
    (
        &["open", "opens", "opened", "opening", "unlock", "unlocked", "uncover"],
        &["close", "closes", "closed", "closing", "shut", "shuts", "shutting", "lock", "locked", "cover"],
    ),
    (&["on"], &["off"]),
    (
        &["light", "ignite", "ignites", "ignited", "kindle", "lit", "start", "activate", "enable", "brighten"],
        &["extinguish", "extinguished", "stop", "deactivate", "disable", "dim"],
    ),
    (&["push", "pushes", "pushed", "pushing", "shove", "press"], &["pull", "pulls", "pulled", "pulling", "yank", "tug"]),
    (&["in", "into", "insert", "inside"], &["out", "remove", "withdraw", "outside"]),
    (
        &["back", "backward", "backwards", "rear", "away", "far", "farther", "further"],
        &["forward", "forwards", "front", "toward", "towards", "near", "nearer", "closer"],
    ),
    (&["left"], &["right"]),
    (&["up", "upward", "upwards", "raise"], &["down", "downward", "downwards"]),
    (&["fill", "connect", "plug"], &["empty", "disconnect", "unplug"]),
];

/// Words that carry no object or action.
const STOPWORDS: [&str; 38] = [
    "the", "a", "an", "of", "to", "for", "me", "you", "i", "it", "its", "that", "this", "these", "those", "please", "could", "can",
    "would", "will", "should", "need", "want", "we", "my", "your", "and", "then", "from", "with", "at", "by", "is", "be", "are", "so",
    "all", "now",
];

/// Why an instruction asks for the contrary of a learned task, or for nothing.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Contrary {
    /// A negation: "don't ...", "never ...".
    Negated { cue: String },
    /// `word` is the opposite of `opposite` in `example`, a training instruction for the same object.
    Opposite { word: String, opposite: String, example: String, via: Option<String> },
}

impl std::fmt::Display for Contrary {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Self::Negated { cue } => write!(f, "it is a negation ({cue:?}): the policy performs tasks, it cannot be told what not to do"),
            Self::Opposite { word, opposite, example, via } => {
                let via = via.as_ref().map_or(String::new(), |v| format!(" (read as {v:?})"));
                write!(f, "{word:?}{via} is the opposite of {opposite:?} in {example:?}, and the policy learned only that direction for this object")
            }
        }
    }
}

/// The lowercase words of a text, apostrophes kept ("don't"), other punctuation dropped.
pub fn words(text: &str) -> Vec<String> {
    text.to_lowercase()
        .replace(['\u{2019}', '`'], "'")
        .split(|c: char| !(c.is_alphanumeric() || c == '\''))
        .filter(|w| !w.is_empty())
        .map(|w| w.trim_matches('\'').to_string())
        .filter(|w| !w.is_empty())
        .collect()
}

/// The negation cue in `text`, if any: "not", "never", "without", "refrain", any "n't" form, "no need",
/// "stop/quit/avoid ...ing", "leave ... alone". The policy does tasks; it cannot refrain from one.
pub fn negation(text: &str) -> Option<String> {
    let w = words(text);
    for (i, word) in w.iter().enumerate() {
        let next = w.get(i + 1).map(String::as_str);
        let cue = match word.as_str() {
            "do" | "does" | "did" if next == Some("not") => Some(format!("{word} not")),
            "stop" | "quit" | "avoid" if next.is_some_and(|n| n.ends_with("ing")) => Some(format!("{word} {}", next.unwrap_or_default())),
            "leave" if w[i + 1..].iter().any(|x| x == "alone" || x == "be" || x == "as") => Some("leave ... alone".into()),
            "never" | "not" | "refrain" | "without" => Some(word.clone()),
            "no" if next.is_some_and(|n| ["need", "more", "longer"].contains(&n)) => Some(word.clone()),
            w if w.ends_with("n't") || w == "dont" || w == "cant" || w == "wont" => Some(word.clone()),
            _ => None,
        };
        if cue.is_some() {
            return cue;
        }
    }
    None
}

/// Which side of which opposite pair a word is on: (pair, side 0 or 1).
pub fn side(word: &str) -> Option<(usize, usize)> {
    OPPOSITES.iter().enumerate().find_map(|(k, (a, b))| {
        if a.contains(&word) {
            Some((k, 0))
        } else if b.contains(&word) {
            Some((k, 1))
        } else {
            None
        }
    })
}

/// Unlisted words placed on a side by their all-MiniLM-L6-v2 neighbours among the listed words.
pub trait WordSides {
    /// The listed word an unlisted `word` reads as, or None when no listed word is clearly nearest.
    fn nearest_listed(&self, word: &str) -> Option<String>;
}

/// Only the lists.
pub struct ListedOnly;

impl WordSides for ListedOnly {
    fn nearest_listed(&self, _word: &str) -> Option<String> {
        None
    }
}

/// The contrary in `text`, checked against `training` (the policy's single-step training instructions)
/// of which `nearest` are the indices nearest to `text` in embedding space, nearest first.
///
/// A word is the opposite of the object's instructions when they use the other side of its pair and
/// never its own side; a pair whose both sides are in `text` ("toward the back") is not read.
pub fn contrary(text: &str, training: &[String], nearest: &[usize], sides: &dyn WordSides) -> Option<Contrary> {
    if let Some(cue) = negation(text) {
        return Some(Contrary::Negated { cue });
    }
    let mine = words(text);
    let all_training: HashSet<String> = training.iter().flat_map(|t| words(t)).collect();
    // (word as written, listed word it reads as, pair, side)
    let read: Vec<(String, String, usize, usize)> = mine
        .iter()
        .filter_map(|w| match side(w) {
            Some((pair, s)) => Some((w.clone(), w.clone(), pair, s)),
            None if STOPWORDS.contains(&w.as_str()) || all_training.contains(w) => None,
            None => sides.nearest_listed(w).and_then(|l| side(&l).map(|(pair, s)| (w.clone(), l, pair, s))),
        })
        .collect();
    let group = object_group(&mine, training, nearest);
    for (written, listed, pair, s) in &read {
        if read.iter().any(|r| r.2 == *pair && r.3 != *s) {
            continue;
        }
        let on_side = |side: usize, i: usize| -> Option<&'static str> {
            let list: &[&'static str] = if side == 0 { OPPOSITES[*pair].0 } else { OPPOSITES[*pair].1 };
            let ws = words(&training[i]);
            list.iter().copied().find(|l| ws.iter().any(|w| w == l))
        };
        if group.iter().any(|&i| on_side(*s, i).is_some()) {
            continue; // the object's own instructions go this way too
        }
        if let Some((i, o)) = group.iter().find_map(|&i| on_side(1 - *s, i).map(|o| (i, o))) {
            let via = (written != listed).then(|| listed.clone());
            return Some(Contrary::Opposite { word: written.clone(), opposite: o.to_string(), example: training[i].clone(), via });
        }
    }
    None
}

/// The training instructions about the same object as `mine`: those sharing the most of its object
/// words; the five nearest when none shares one. Object words are its words that are no stopword, no
/// action word, and no verb (a word that only ever starts a training instruction, as imperatives do).
fn object_group(mine: &[String], training: &[String], nearest: &[usize]) -> Vec<usize> {
    let tokens: Vec<Vec<String>> = training.iter().map(|t| words(t)).collect();
    let first: HashSet<&str> = tokens.iter().filter_map(|w| w.first().map(String::as_str)).collect();
    let later: HashSet<&str> = tokens.iter().flat_map(|w| w.iter().skip(1).map(String::as_str)).collect();
    let objects: HashSet<&str> = mine
        .iter()
        .map(String::as_str)
        .filter(|w| !STOPWORDS.contains(w) && side(w).is_none() && (!first.contains(w) || later.contains(w)))
        .collect();
    let overlap: Vec<usize> = tokens.iter().map(|t| objects.iter().filter(|o| t.iter().any(|w| w == *o)).count()).collect();
    let most = overlap.iter().copied().max().unwrap_or(0);
    if most == 0 {
        return nearest.iter().copied().take(5).collect();
    }
    (0..training.len()).filter(|&i| overlap[i] == most).collect()
}

#[cfg(test)]
#[path = "instruction_contrary_tests.rs"]
mod tests;
