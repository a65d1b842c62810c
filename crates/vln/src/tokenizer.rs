//! bert-base-uncased WordPiece for instructions: `[CLS] wordpieces [SEP]`,
//! at most 200 ids, identical to HF's BertTokenizer (and so to DUET's
//! `instr_encodings`).
//!
//! Built on the HF `tokenizers` crate as a pipeline of its parts: BERT
//! normaliser (clean text, split CJK characters, lowercase, strip accents),
//! BERT pre-tokeniser (whitespace and punctuation), WordPiece (`##`
//! continuations, `[UNK]` for words over 100 characters or with no
//! decomposition) and BERT post-processing. A `tokenizer.json` replaces the
//! whole pipeline when given.

use std::path::{Path, PathBuf};

use tokenizers::decoders::wordpiece::WordPiece as WordPieceDecoder;
use tokenizers::models::wordpiece::WordPiece;
use tokenizers::normalizers::BertNormalizer;
use tokenizers::pre_tokenizers::bert::BertPreTokenizer;
use tokenizers::processors::bert::BertProcessing;
use tokenizers::{AddedToken, Tokenizer, TruncationParams};

use crate::error::{Error, Result};

/// DUET's `max_instr_len`.
pub const MAX_INSTR_LEN: usize = 200;

/// The special tokens the network relies on, by id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpecialIds {
    pub pad: u32,
    pub unk: u32,
    pub cls: u32,
    pub sep: u32,
    pub mask: u32,
}

pub struct InstrTokenizer {
    inner: Tokenizer,
    source: PathBuf,
    special: SpecialIds,
    max_len: usize,
}

impl InstrTokenizer {
    /// From a BERT `vocab.txt` (one token per line, id = line number).
    pub fn from_vocab(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        // Read it ourselves first so a missing file is an Io error naming it.
        std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        let model = WordPiece::from_file(&path.to_string_lossy())
            .unk_token("[UNK]".into())
            .continuing_subword_prefix("##".into())
            .max_input_chars_per_word(100)
            .build()
            .map_err(|e| Error::invalid(path, "vocab", format!("cannot build WordPiece: {e}")))?;
        let mut inner = Tokenizer::new(model);
        let special = special_ids(&inner, path)?;
        inner
            .with_normalizer(Some(BertNormalizer::new(true, true, None, true)))
            .with_pre_tokenizer(Some(BertPreTokenizer))
            .with_post_processor(Some(BertProcessing::new(
                ("[SEP]".into(), special.sep),
                ("[CLS]".into(), special.cls),
            )))
            .with_decoder(Some(WordPieceDecoder::new("##".into(), true)));
        // As in HF's BertTokenizer: special tokens in the text stay whole, and
        // decoding can skip them.
        let specials: Vec<AddedToken> = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]"]
            .iter()
            .map(|t| AddedToken::from(*t, true))
            .collect();
        inner.add_special_tokens(&specials);
        Self::finish(inner, path, special, MAX_INSTR_LEN)
    }

    /// From an HF `tokenizer.json` (its own normaliser and post-processor).
    pub fn from_tokenizer_json(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
        let inner = Tokenizer::from_file(path).map_err(|e| {
            Error::invalid(
                path,
                "tokenizer",
                format!("not a usable tokenizer.json: {e}"),
            )
        })?;
        let special = special_ids(&inner, path)?;
        Self::finish(inner, path, special, MAX_INSTR_LEN)
    }

    /// `tokenizer.json` by extension `.json`, otherwise a `vocab.txt`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        if path.extension().is_some_and(|e| e == "json") {
            Self::from_tokenizer_json(path)
        } else {
            Self::from_vocab(path)
        }
    }

    fn finish(
        mut inner: Tokenizer,
        path: &Path,
        special: SpecialIds,
        max_len: usize,
    ) -> Result<Self> {
        // HF-style truncation keeps [CLS] .. [SEP] within max_len.
        inner
            .with_truncation(Some(TruncationParams {
                max_length: max_len,
                ..Default::default()
            }))
            .map_err(|e| Error::invalid(path, "truncation", e.to_string()))?;
        inner.with_padding(None);
        Ok(InstrTokenizer {
            inner,
            source: path.to_path_buf(),
            special,
            max_len,
        })
    }

    /// Changes the id budget (including `[CLS]` and `[SEP]`); at least 2.
    pub fn with_max_len(self, max_len: usize) -> Result<Self> {
        let path = self.source.clone();
        if max_len < 2 {
            return Err(Error::invalid(
                &path,
                "max_len",
                format!("{max_len}: need room for [CLS] and [SEP]"),
            ));
        }
        Self::finish(self.inner, &path, self.special, max_len)
    }

    pub fn max_len(&self) -> usize {
        self.max_len
    }

    pub fn special(&self) -> SpecialIds {
        self.special
    }

    pub fn vocab_size(&self) -> usize {
        self.inner.get_vocab_size(true)
    }

    pub fn token_to_id(&self, token: &str) -> Option<u32> {
        self.inner.token_to_id(token)
    }

    pub fn id_to_token(&self, id: u32) -> Option<String> {
        self.inner.id_to_token(id)
    }

    /// `[CLS] wordpieces [SEP]` ids, truncated to `max_len`.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self
            .inner
            .encode_fast(text, true)
            .map_err(|e| Error::invalid(&self.source, text, format!("tokenisation failed: {e}")))?;
        Ok(enc.get_ids().to_vec())
    }

    /// Encodes many texts on the rayon pool, keeping their order.
    pub fn encode_batch(&self, texts: &[&str]) -> Result<Vec<Vec<u32>>> {
        let encs = self
            .inner
            .encode_batch_fast(texts.to_vec(), true)
            .map_err(|e| {
                Error::invalid(&self.source, "batch", format!("tokenisation failed: {e}"))
            })?;
        Ok(encs.iter().map(|e| e.get_ids().to_vec()).collect())
    }

    /// The wordpieces of `ids` joined back into text (special tokens dropped).
    pub fn decode(&self, ids: &[u32]) -> Result<String> {
        self.inner
            .decode(ids, true)
            .map_err(|e| Error::invalid(&self.source, "decode", e.to_string()))
    }

    /// Saves the pipeline as an HF `tokenizer.json`, atomically.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let json = self
            .inner
            .to_string(false)
            .map_err(|e| Error::invalid(path, "tokenizer", format!("cannot serialise: {e}")))?;
        crate::atomic::write_atomic(path, json.as_bytes())
    }
}

fn special_ids(t: &Tokenizer, path: &Path) -> Result<SpecialIds> {
    let id = |tok: &str| {
        t.token_to_id(tok)
            .ok_or_else(|| Error::invalid(path, tok, "special token missing from the vocabulary"))
    };
    Ok(SpecialIds {
        pad: id("[PAD]")?,
        unk: id("[UNK]")?,
        cls: id("[CLS]")?,
        sep: id("[SEP]")?,
        mask: id("[MASK]")?,
    })
}
