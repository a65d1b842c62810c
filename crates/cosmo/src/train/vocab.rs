//! A word-level vocabulary for synthetic instructions: the synthetic
//! language is small and closed, so a vocabulary built from the training
//! instructions keeps the embedding table (and the MLM head) tiny for
//! CPU-sized runs. Words never seen in training map to [UNK].

use std::collections::{BTreeMap, HashMap};

pub const PAD: u32 = 0;
pub const UNK: u32 = 1;
pub const CLS: u32 = 2;
pub const SEP: u32 = 3;
pub const MASK: u32 = 4;
const SPECIAL: [&str; 5] = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"];

#[derive(Clone, Debug)]
pub struct WordVocab {
    words: Vec<String>,
    index: HashMap<String, u32>,
}

/// Lower-cased words and single punctuation marks.
pub fn words(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for ch in text.chars() {
        if ch.is_alphanumeric() || ch == '\'' {
            cur.extend(ch.to_lowercase());
        } else {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            if !ch.is_whitespace() {
                out.push(ch.to_string());
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

impl WordVocab {
    /// Every word of `texts`, most frequent first (ties alphabetical), after the specials.
    pub fn build<'a>(texts: impl IntoIterator<Item = &'a str>) -> Self {
        let mut count: BTreeMap<String, usize> = BTreeMap::new();
        for t in texts {
            for w in words(t) {
                *count.entry(w).or_default() += 1;
            }
        }
        let mut by_freq: Vec<(String, usize)> = count.into_iter().collect();
        by_freq.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let words: Vec<String> = SPECIAL
            .iter()
            .map(|s| s.to_string())
            .chain(by_freq.into_iter().map(|(w, _)| w))
            .collect();
        let index = words
            .iter()
            .enumerate()
            .map(|(i, w)| (w.clone(), i as u32))
            .collect();
        WordVocab { words, index }
    }

    pub fn len(&self) -> usize {
        self.words.len()
    }
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }
    pub fn word(&self, id: u32) -> &str {
        self.words.get(id as usize).map_or("[UNK]", String::as_str)
    }

    /// `[CLS] words [SEP]`, truncated to `max_len` tokens (keeping [SEP]).
    pub fn encode(&self, text: &str, max_len: usize) -> Vec<u32> {
        let mut ids = vec![CLS];
        ids.extend(
            words(text)
                .iter()
                .map(|w| self.index.get(w).copied().unwrap_or(UNK)),
        );
        ids.truncate(max_len.max(2) - 1);
        ids.push(SEP);
        ids
    }
}
