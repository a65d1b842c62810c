//! `cosmo.Tokenizer`: the instruction tokenizer (bert-base-uncased
//! WordPiece, `[CLS] wordpieces [SEP]`, as DUET's `instr_encodings`).

use std::path::PathBuf;

use numpy::ndarray::Array2;
use numpy::IntoPyArray;
use pyo3::exceptions::PyFileExistsError;
use pyo3::prelude::*;
use pyo3::types::{PyString, PyTuple};
use vln::tokenizer::{InstrTokenizer, MAX_INSTR_LEN};

use crate::error::Result;

/// bert-base-uncased WordPiece for instructions, identical to HF's
/// ``BertTokenizer``: ``[CLS] wordpieces [SEP]`` ids, truncated to ``max_len``.
///
/// Example::
///
///     tok = cosmo.Tokenizer.from_vocab("bert/vocab.txt")
///     tok.encode("walk past the table")   # [101, 3328, 2627, 1996, 2795, 102]
///     ids, mask = tok.encode_batch(["go left", "stop"], pad=True)
#[pyclass(module = "cosmo", name = "Tokenizer", frozen)]
pub struct PyTokenizer {
    inner: InstrTokenizer,
    /// The file it was built from, and which constructor read it.
    source: PathBuf,
    constructor: &'static str,
}

impl PyTokenizer {
    fn build(
        py: Python<'_>,
        path: PathBuf,
        max_len: usize,
        constructor: &'static str,
    ) -> Result<Self> {
        let inner = py.detach(|| {
            let tok = if constructor == "from_vocab" {
                InstrTokenizer::from_vocab(&path)?
            } else {
                InstrTokenizer::from_tokenizer_json(&path)?
            };
            tok.with_max_len(max_len)
        })?;
        Ok(PyTokenizer {
            inner,
            source: path,
            constructor,
        })
    }
}

#[pymethods]
impl PyTokenizer {
    /// Builds the BERT pipeline over a ``vocab.txt`` (one token per line, id = line number - 1).
    ///
    /// ``max_len`` counts ``[CLS]`` and ``[SEP]`` (DUET's ``max_instr_len`` is 200).
    /// Raises FileNotFoundError for a missing file and cosmo.DataError for a
    /// vocabulary without the special tokens or a ``max_len`` under 2.
    #[staticmethod]
    #[pyo3(signature = (path, max_len = MAX_INSTR_LEN), text_signature = "(path, max_len=200)")]
    fn from_vocab(py: Python<'_>, path: PathBuf, max_len: usize) -> Result<Self> {
        Self::build(py, path, max_len, "from_vocab")
    }

    /// Loads an HF ``tokenizer.json`` (its own normaliser, pre-tokeniser and
    /// post-processor); the special tokens must be in its vocabulary.
    ///
    /// Raises FileNotFoundError for a missing file and cosmo.DataError for one
    /// that is not a usable ``tokenizer.json``.
    #[staticmethod]
    #[pyo3(signature = (path, max_len = MAX_INSTR_LEN), text_signature = "(path, max_len=200)")]
    fn from_file(py: Python<'_>, path: PathBuf, max_len: usize) -> Result<Self> {
        Self::build(py, path, max_len, "from_file")
    }

    /// The ids of one text: ``[CLS] wordpieces [SEP]``, at most ``max_len``.
    fn encode(&self, text: &str) -> Result<Vec<u32>> {
        Ok(self.inner.encode(text)?)
    }

    /// Encodes many texts in parallel (the GIL is released), keeping their order.
    ///
    /// Returns a list of id lists; with ``pad=True``, a pair ``(ids, mask)`` of
    /// 2-D numpy arrays shaped ``(len(texts), longest)``: ``ids`` int64, padded
    /// with ``pad_id``; ``mask`` bool, True on real tokens.
    #[pyo3(signature = (texts, pad = false))]
    fn encode_batch<'py>(
        &self,
        py: Python<'py>,
        texts: Vec<String>,
        pad: bool,
    ) -> Result<Bound<'py, PyAny>> {
        let encoded = py.detach(|| {
            let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
            self.inner.encode_batch(&refs)
        })?;
        if !pad {
            return Ok(encoded.into_pyobject(py)?.into_any());
        }
        let (ids, mask) = padded(&encoded, self.inner.special().pad);
        let tuple = PyTuple::new(
            py,
            [
                ids.into_pyarray(py).into_any(),
                mask.into_pyarray(py).into_any(),
            ],
        )?;
        Ok(tuple.into_any())
    }

    /// The text of ``ids`` (wordpieces joined, special tokens dropped).
    fn decode(&self, ids: Vec<u32>) -> Result<String> {
        Ok(self.inner.decode(&ids)?)
    }

    /// The id of a token, or None when it is not in the vocabulary.
    fn token_to_id(&self, token: &str) -> Option<u32> {
        self.inner.token_to_id(token)
    }

    /// The token of an id, or None when the id is out of range.
    fn id_to_token(&self, id: u32) -> Option<String> {
        self.inner.id_to_token(id)
    }

    /// Writes the pipeline as an HF ``tokenizer.json`` (readable by
    /// ``Tokenizer.from_file``); an existing file is replaced only with ``force=True``.
    #[pyo3(signature = (path, force = false))]
    fn save(&self, path: PathBuf, force: bool) -> Result<()> {
        if path.exists() && !force {
            // Python appends the path: "[Errno 17] <msg>: '<path>'".
            let msg = "already exists; pass force=True to replace it";
            return Err(PyFileExistsError::new_err((17, msg, path.display().to_string())).into());
        }
        Ok(self.inner.save_json(&path)?)
    }

    /// Most ids per text, ``[CLS]`` and ``[SEP]`` included.
    #[getter]
    fn max_len(&self) -> usize {
        self.inner.max_len()
    }

    /// Number of tokens, special ones included.
    #[getter]
    fn vocab_size(&self) -> usize {
        self.inner.vocab_size()
    }

    /// Id of ``[PAD]``.
    #[getter]
    fn pad_id(&self) -> u32 {
        self.inner.special().pad
    }

    /// Id of ``[UNK]``.
    #[getter]
    fn unk_id(&self) -> u32 {
        self.inner.special().unk
    }

    /// Id of ``[CLS]``.
    #[getter]
    fn cls_id(&self) -> u32 {
        self.inner.special().cls
    }

    /// Id of ``[SEP]``.
    #[getter]
    fn sep_id(&self) -> u32 {
        self.inner.special().sep
    }

    /// Id of ``[MASK]``.
    #[getter]
    fn mask_id(&self) -> u32 {
        self.inner.special().mask
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let path = PyString::new(py, &self.source.to_string_lossy()).repr()?;
        Ok(format!(
            "Tokenizer.{}({path}, max_len={})",
            self.constructor,
            self.inner.max_len()
        ))
    }
}

/// Right-pads id lists into an int64 matrix and its bool mask.
fn padded(encoded: &[Vec<u32>], pad: u32) -> (Array2<i64>, Array2<bool>) {
    let width = encoded.iter().map(Vec::len).max().unwrap_or(0);
    let mut ids = Array2::from_elem((encoded.len(), width), i64::from(pad));
    let mut mask = Array2::from_elem((encoded.len(), width), false);
    for (r, row) in encoded.iter().enumerate() {
        for (c, &id) in row.iter().enumerate() {
            ids[[r, c]] = i64::from(id);
            mask[[r, c]] = true;
        }
    }
    (ids, mask)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTokenizer>()?;
    Ok(())
}
