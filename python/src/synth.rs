//! `cosmo.synth`: writes a synthetic dataset folder, as `cosmo synth` does.

use std::path::{Path, PathBuf};

use pyo3::exceptions::{PyFileExistsError, PyNotADirectoryError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vln::features::{FEAT_DIM, LOGIT_DIM};
use vln::synth::write::{out_dir_state, write_world, OutDir, WriteSummary};
use vln::synth::{generate, Split, SynthConfig};
use vln::tokenizer::InstrTokenizer;

use crate::error::Result;

/// Refuses an existing file, or a folder with anything in it unless `force`.
fn check_out(out: &Path, force: bool) -> PyResult<()> {
    let shown = out.display().to_string();
    // Python appends the path itself: "[Errno 17] <msg>: '<path>'".
    match out_dir_state(out) {
        OutDir::NotAFolder => Err(PyNotADirectoryError::new_err((
            20,
            "exists and is not a folder",
            shown,
        ))),
        OutDir::Used if !force => Err(PyFileExistsError::new_err((
            17,
            "folder is not empty; pass force=True to write into it",
            shown,
        ))),
        _ => Ok(()),
    }
}

/// `{split: f(split)}` over the splits the folder holds (train_aug only
/// when the world has augmented paths).
fn per_split<'py, T: IntoPyObject<'py>>(
    py: Python<'py>,
    s: &WriteSummary,
    f: impl Fn(Split) -> T,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (sp, _) in &s.r2r {
        d.set_item(sp.name(), f(*sp))?;
    }
    Ok(d)
}

fn summary<'py>(py: Python<'py>, out: &Path, s: &WriteSummary) -> PyResult<Bound<'py, PyDict>> {
    let count =
        |list: &[(Split, usize)], sp: Split| list.iter().find(|x| x.0 == sp).map_or(0, |x| x.1);
    let annotations = PyDict::new(py);
    annotations.set_item(
        "r2r",
        per_split(py, s, |sp| {
            out.join("R2R").join(format!("R2R_{}.json", sp.name()))
        })?,
    )?;
    annotations.set_item(
        "reverie",
        per_split(py, s, |sp| {
            out.join("REVERIE")
                .join(format!("REVERIE_{}.json", sp.name()))
        })?,
    )?;
    let features = PyDict::new(py);
    features.set_item("views", out.join("features").join("views.hdf5"))?;
    features.set_item("objects", out.join("features").join("objects.hdf5"))?;
    let d = PyDict::new(py);
    d.set_item("out", out)?;
    d.set_item("scans", s.scans)?;
    d.set_item("viewpoints", s.viewpoints)?;
    d.set_item("r2r", per_split(py, s, |sp| count(&s.r2r, sp))?)?;
    d.set_item("reverie", per_split(py, s, |sp| count(&s.reverie, sp))?)?;
    d.set_item("connectivity", out.join("connectivity"))?;
    d.set_item("annotations", annotations)?;
    d.set_item("bboxes", out.join("REVERIE").join("BBox"))?;
    d.set_item("features", features)?;
    d.set_item("bbox_files", s.bbox_files)?;
    d.set_item("view_datasets", s.view_datasets)?;
    d.set_item("object_datasets", s.object_datasets)?;
    Ok(d)
}

/// Writes a synthetic VLN world into ``out``, exactly as ``cosmo synth`` does.
///
/// Procedural houses (Matterport-style connectivity graphs), R2R and REVERIE
/// annotations for the train, val_seen, val_unseen and test splits, REVERIE
/// BBox files and HDF5 view/object features, plus ``synth.json`` and a README.
/// The same arguments always give the same files.
///
/// Args:
///     out: the folder to write; created if missing. A folder that already holds
///         anything is refused unless ``force=True`` (which replaces same-named
///         files and leaves the others).
///     houses: number of scans; with 3 or more, some are held out for val_unseen and test.
///     seed: generator seed.
///     feature_dim, logit_dim: view-feature width; files hold 768 columns
///         optionally followed by 1000 logits (``logit_dim`` 1000 or 0).
///     train_paths: paths per training house (R2R and REVERIE each).
///     unseen_paths: paths per val_unseen / test house.
///     vocab: a BERT ``vocab.txt``; when given every item also carries DUET's
///         ``instr_encodings``. None writes instructions only.
///     force: write into a non-empty folder.
///     aug_paths: augmented paths per training house in a ``train_aug`` split
///         (pretraining's extra data, ``pretrain.splits``); 0 writes none.
///     aug_houses: extra houses whose paths are in ``train_aug`` only.
///
/// Returns:
///     A dict: ``out``, ``scans``, ``viewpoints``, ``r2r`` and ``reverie``
///     (paths per split), ``connectivity`` (folder), ``annotations``
///     (``{"r2r"|"reverie": {split: file}}``), ``bboxes`` (folder), ``features``
///     (``{"views", "objects"}`` files), ``bbox_files``, ``view_datasets``,
///     ``object_datasets``. Paths are ``pathlib.Path``.
///
/// Raises:
///     FileExistsError: ``out`` is not empty and ``force`` is False.
///     NotADirectoryError: ``out`` is a file.
///     ValueError: a feature width the files cannot hold, or ``aug_houses``
///         without ``aug_paths``.
///     FileNotFoundError: ``vocab`` does not exist.
///
/// Example::
///
///     w = cosmo.synth("/tmp/world", houses=4)
///     cosmo.score("r2r", w["connectivity"], w["annotations"]["r2r"]["val_unseen"], preds)
#[pyfunction]
#[pyo3(signature = (
    out, houses = 60, seed = 0, feature_dim = 768, logit_dim = 1000,
    train_paths = 30, unseen_paths = 20, vocab = None, force = false,
    aug_paths = 0, aug_houses = 0
))]
#[allow(clippy::too_many_arguments)]
fn synth<'py>(
    py: Python<'py>,
    out: PathBuf,
    houses: usize,
    seed: u64,
    feature_dim: usize,
    logit_dim: usize,
    train_paths: usize,
    unseen_paths: usize,
    vocab: Option<PathBuf>,
    force: bool,
    aug_paths: usize,
    aug_houses: usize,
) -> Result<Bound<'py, PyDict>> {
    if aug_houses > 0 && aug_paths == 0 {
        return Err(PyValueError::new_err(format!(
            "aug_houses={aug_houses} needs aug_paths > 0: its houses would hold no paths"
        ))
        .into());
    }
    if feature_dim != FEAT_DIM || !(logit_dim == 0 || logit_dim == LOGIT_DIM) {
        return Err(PyValueError::new_err(format!(
            "feature_dim={feature_dim}, logit_dim={logit_dim}: feature files hold {FEAT_DIM} \
             columns, optionally followed by {LOGIT_DIM} logits (logit_dim {LOGIT_DIM} or 0)"
        ))
        .into());
    }
    check_out(&out, force)?;
    let cfg = SynthConfig {
        seed,
        houses,
        feature_dim,
        logit_dim,
        train_paths,
        unseen_paths,
        aug_houses,
        aug_paths,
        ..SynthConfig::default()
    };
    let written = py.detach(|| -> vln::Result<WriteSummary> {
        let tok = vocab.as_ref().map(InstrTokenizer::from_vocab).transpose()?;
        let world = generate(&cfg);
        write_world(&world, &out, tok.as_ref())
    })?;
    Ok(summary(py, &out, &written)?)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    Ok(())
}
