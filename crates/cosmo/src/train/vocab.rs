//! A word-level vocabulary for synthetic instructions: the synthetic
//! language is small and closed, so a vocabulary built from the training
//! instructions keeps the embedding table (and the MLM head) tiny for
//! CPU-sized runs. Words never seen in training map to [UNK].
//!
//! [`Specials`] and [`Vocab`] describe whichever vocabulary a run's data
//! uses: this one (synthetic data) or BERT's WordPiece (dataset folders).

use std::collections::{BTreeMap, HashMap};

pub const PAD: u32 = 0;
pub const UNK: u32 = 1;
pub const CLS: u32 = 2;
pub const SEP: u32 = 3;
pub const MASK: u32 = 4;
const SPECIAL: [&str; 5] = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"];

/// bert-base-uncased's vocabulary size (the model's `vocab` on real data).
pub const BERT_VOCAB: usize = 30522;

/// The special token ids the trainer relies on (padding in text batches,
/// MLM masking), carried by the data so both vocabularies work.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Specials {
    pub pad: u32,
    pub cls: u32,
    pub sep: u32,
    pub mask: u32,
    /// Ids from here to the vocabulary's end are words (MLM's random
    /// replacements are drawn from them).
    pub first_word: u32,
}

impl Specials {
    /// The word vocabulary's ([`WordVocab`]).
    pub const WORDS: Specials = Specials {
        pad: PAD,
        cls: CLS,
        sep: SEP,
        mask: MASK,
        first_word: SPECIAL.len() as u32,
    };
    /// bert-base-uncased's: [PAD] 0, [CLS] 101, [SEP] 102, [MASK] 103; ids
    /// below 999 are `[unused*]` and specials.
    pub const BERT: Specials = Specials {
        pad: 0,
        cls: 101,
        sep: 102,
        mask: 103,
        first_word: 999,
    };

    /// The ids of a BERT-style tokenizer (first word: the first id past
    /// [MASK] whose token is not bracketed, as `[unused7]`).
    pub fn of_tokenizer(tok: &vln::tokenizer::InstrTokenizer) -> Specials {
        let s = tok.special();
        let size = tok.vocab_size() as u32;
        let first_word = (s.mask + 1..size)
            .find(|&id| {
                tok.id_to_token(id)
                    .is_some_and(|t| !(t.starts_with('[') && t.ends_with(']')))
            })
            .unwrap_or(s.mask + 1);
        Specials {
            pad: s.pad,
            cls: s.cls,
            sep: s.sep,
            mask: s.mask,
            first_word,
        }
    }

    /// Whether `id` is [CLS], [SEP] or [PAD] (never masked).
    pub fn is_marker(&self, id: u32) -> bool {
        id == self.cls || id == self.sep || id == self.pad
    }
}

/// The vocabulary the token ids come from: the synthetic word vocabulary
/// built in-process, or a BERT WordPiece vocabulary of `size` ids (dataset
/// folders: DUET's `instr_encodings` or `vln::tokenizer`).
#[derive(Clone, Debug)]
pub enum Vocab {
    Words(WordVocab),
    WordPiece { size: usize },
}

impl Vocab {
    pub fn len(&self) -> usize {
        match self {
            Vocab::Words(w) => w.len(),
            Vocab::WordPiece { size } => *size,
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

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
