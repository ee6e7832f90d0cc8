//! Recognising "stop" in an instruction, however it is typed: the text is brought to Unicode
//! compatibility form (NFKC, so full-width "ＳＴＯＰ" reads "STOP"), lower-cased and split into words at
//! anything that is not a letter or digit; an instruction that contains any configured stop word, or
//! no word at all, is a stop. Erring toward stopping is deliberate: "stop the kettle" halts the arm.

use unicode_normalization::UnicodeNormalization;

/// The default stop words (`stop_words` in the node config).
pub fn default_stop_words() -> Vec<String> {
    ["stop", "halt", "freeze"].iter().map(|s| s.to_string()).collect()
}

/// A stop-word matcher built once from the configured words.
#[derive(Debug, Clone)]
pub struct StopWords {
    words: Vec<String>,
}

/// NFKC, lower case, words of letters and digits.
fn words(text: &str) -> Vec<String> {
    let folded: String = text.nfkc().collect::<String>().to_lowercase();
    folded.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(String::from).collect()
}

impl StopWords {
    pub fn new(configured: &[String]) -> Self {
        Self { words: configured.iter().flat_map(|w| words(w)).collect() }
    }

    /// True if the instruction asks the arm to stop (or says nothing at all).
    pub fn is_stop(&self, instruction: &str) -> bool {
        let found = words(instruction);
        found.is_empty() || found.iter().any(|w| self.words.contains(w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_is_recognised_however_it_is_typed() {
        let s = StopWords::new(&default_stop_words());
        for text in
            ["stop", "Stop!", "STOP.", "  please stop! ", "ＳＴＯＰ", "ｓｔｏｐ", "halt", "Freeze!!", "stop the kettle", "", " ...? "]
        {
            assert!(s.is_stop(text), "{text:?} should stop");
        }
        for text in ["open the microwave", "stopper in the sink", "unstoppable", "move the kettle", "turn on the light"] {
            assert!(!s.is_stop(text), "{text:?} is not a stop");
        }
        let custom = StopWords::new(&["Arrête".to_string()]);
        assert!(custom.is_stop("ARRÊTE !") && !custom.is_stop("stop"));
    }
}
