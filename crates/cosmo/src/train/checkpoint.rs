//! Checkpoints: the model as safetensors (burn-store), the AdamW state as a
//! burnpack, and a JSON manifest. The manifest names both files with their
//! sizes and FNV-1a hashes, the model config and the parameter ids the
//! optimizer state is keyed by, and the trainer state (step, data order,
//! best score), so a checkpoint is either complete and consistent or refused
//! with a message saying which file is wrong.
//!
//! Kill safety: the data files are named by their hash
//! (`last.model.<fnv1a>.safetensors`), so a new checkpoint never writes over
//! the files the current manifest names. Each file is written atomically
//! (`vln::atomic`: temp file, fsync, rename, fsync of the folder) and the
//! manifest is renamed into place last: that rename is the one commit point.
//! Only after it are the previous version's files removed. A crash at any
//! moment leaves either the old checkpoint or the new one, whole.

use std::path::{Path, PathBuf};

use burn::module::{ModuleMapper, Param, ParamId};
use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::config::NavModelConfig;
use crate::error::CosmoError;
use crate::model::NavModel;

use super::failpoint;
use super::rng::init_unseeded;
use super::schedule::param_ids;

const FORMAT: &str = "cosmo-checkpoint";
const VERSION: u32 = 1;

#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    pub name: String,
    pub bytes: u64,
    pub fnv1a: String,
}

#[derive(Serialize, Deserialize, Clone, Debug)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub model_config: NavModelConfig,
    /// Float parameter ids in visiting order (the optimizer state's keys).
    pub param_ids: Vec<u64>,
    pub model: FileEntry,
    pub optimizer: Option<FileEntry>,
    /// Trainer state: phase, step, data order, best score, ...
    pub state: serde_json::Value,
}

pub fn fnv1a(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Writes `bytes` to `path` atomically (`vln::atomic`), creating its folder.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), CosmoError> {
    let err = |detail: String| CosmoError::Load {
        file: path.display().to_string(),
        detail,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create folder: {e}")))?;
    }
    vln::atomic::write_atomic(path, bytes).map_err(|e| err(format!("cannot write: {e}")))
}

/// The manifest of checkpoint `base` (e.g. `runs/x/last` or `runs/x/last.json`).
pub fn manifest_path(base: &Path) -> PathBuf {
    PathBuf::from(format!("{}.json", stem(base)))
}

/// `base` without a trailing `.json`.
fn stem(base: &Path) -> String {
    let s = base.display().to_string();
    s.strip_suffix(".json").unwrap_or(&s).to_string()
}

/// Whether `name` (a file name) is a data file of checkpoint `stem_name`:
/// `STEM.model.*` or `STEM.optim.*`, any version (legacy unhashed names too).
fn is_data_file(stem_name: &str, name: &str) -> bool {
    ["model", "optim"].iter().any(|kind| {
        name.strip_prefix(stem_name)
            .and_then(|r| r.strip_prefix('.'))
            .and_then(|r| r.strip_prefix(kind))
            .is_some_and(|r| r.starts_with('.'))
    })
}

/// Every file of checkpoint `base` that exists: its manifest and the data
/// files of every version (the committed one and any a crash left behind).
pub fn files(base: &Path) -> Vec<PathBuf> {
    let manifest = manifest_path(base);
    let dir = folder(&manifest);
    let stem_name = file_name(Path::new(&stem(base)));
    let mut all: Vec<PathBuf> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_data_file(&stem_name, &file_name(p)))
        .collect();
    all.sort();
    if manifest.exists() {
        all.insert(0, manifest);
    }
    all
}

/// The weights file the committed manifest of `base` names.
pub fn weights_path(base: &Path) -> Result<PathBuf, CosmoError> {
    let m = read_manifest(base)?;
    Ok(folder(&manifest_path(base)).join(m.model.name))
}

fn folder(file: &Path) -> PathBuf {
    file.parent().map(Path::to_path_buf).unwrap_or_default()
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The model's weights as safetensors bytes.
pub fn model_bytes<M: ModuleSnapshot>(model: &M) -> Result<Vec<u8>, CosmoError> {
    let mut store = SafetensorsStore::from_bytes(None);
    model.save_into(&mut store).map_err(|e| CosmoError::Load {
        file: "<model>".into(),
        detail: format!("cannot serialise: {e:?}"),
    })?;
    store.get_bytes().map_err(|e| CosmoError::Load {
        file: "<model>".into(),
        detail: format!("cannot serialise: {e:?}"),
    })
}

/// Saves a checkpoint: the data files under their hashes, then the manifest
/// (the commit point), then the previous version's files are removed.
pub fn save<M: ModuleSnapshot>(
    base: &Path,
    model: &M,
    cfg: &NavModelConfig,
    optim: Option<&ModuleOptimizer>,
    state: serde_json::Value,
) -> Result<(), CosmoError> {
    let manifest_path = manifest_path(base);
    let dir = folder(&manifest_path);
    let stem_name = file_name(Path::new(&stem(base)));
    let label = format!("checkpoint:{stem_name}");
    // Writes one data file under its hash and returns its manifest entry.
    let put = |kind: &str, ext: &str, bytes: &[u8]| -> Result<FileEntry, CosmoError> {
        let hash = fnv1a(bytes);
        let name = format!("{stem_name}.{kind}.{hash}.{ext}");
        atomic_write(&dir.join(&name), bytes)?;
        failpoint::stall(&format!("{label}:{kind}"));
        Ok(FileEntry {
            name,
            bytes: bytes.len() as u64,
            fnv1a: hash,
        })
    };
    let model_entry = put("model", "safetensors", &model_bytes(model)?)?;
    let optimizer = match optim {
        Some(o) => {
            let ob = o.into_bytes().map_err(|e| CosmoError::Load {
                file: manifest_path.display().to_string(),
                detail: format!("cannot serialise the optimizer state: {e:?}"),
            })?;
            Some(put("optim", "bpk", &ob)?)
        }
        None => None,
    };
    let manifest = Manifest {
        format: FORMAT.into(),
        version: VERSION,
        model_config: cfg.clone(),
        param_ids: param_ids(model)
            .into_iter()
            .map(|(id, _)| id.val())
            .collect(),
        model: model_entry,
        optimizer,
        state,
    };
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| CosmoError::Load {
        file: manifest_path.display().to_string(),
        detail: format!("cannot serialise the manifest: {e}"),
    })?;
    atomic_write(&manifest_path, text.as_bytes())?;
    failpoint::stall(&format!("{label}:manifest"));
    // Committed: the files of earlier versions are garbage now.
    let keep: Vec<&str> = std::iter::once(manifest.model.name.as_str())
        .chain(manifest.optimizer.as_ref().map(|o| o.name.as_str()))
        .collect();
    for old in files(base).into_iter().skip(1) {
        if !keep.contains(&file_name(&old).as_str()) {
            std::fs::remove_file(&old).map_err(|e| CosmoError::Load {
                file: old.display().to_string(),
                detail: format!("cannot remove a superseded checkpoint file: {e}"),
            })?;
        }
    }
    vln::atomic::sync_dir(Some(&dir)).map_err(|e| CosmoError::Load {
        file: dir.display().to_string(),
        detail: format!("cannot flush the folder: {e}"),
    })
}

fn read_checked(dir: &Path, entry: &FileEntry, what: &str) -> Result<Vec<u8>, CosmoError> {
    let path = dir.join(&entry.name);
    let file = path.display().to_string();
    let bytes = std::fs::read(&path).map_err(|e| CosmoError::Load {
        file: file.clone(),
        detail: format!("cannot read the checkpoint's {what}: {e}"),
    })?;
    if bytes.len() as u64 != entry.bytes {
        return Err(CosmoError::Load {
            file,
            detail: format!(
                "truncated or altered {what}: expected {} bytes (as the manifest records), found {}",
                entry.bytes,
                bytes.len()
            ),
        });
    }
    if fnv1a(&bytes) != entry.fnv1a {
        return Err(CosmoError::Load {
            file,
            detail: format!("corrupt {what}: its FNV-1a hash does not match the manifest"),
        });
    }
    Ok(bytes)
}

/// Reads and validates the manifest of checkpoint `base` (or `base.json`).
pub fn read_manifest(base: &Path) -> Result<Manifest, CosmoError> {
    let manifest_path = manifest_path(base);
    let file = manifest_path.display().to_string();
    let text = std::fs::read_to_string(&manifest_path).map_err(|e| CosmoError::Load {
        file: file.clone(),
        detail: format!("cannot read the checkpoint manifest: {e}"),
    })?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| CosmoError::Load {
        file: file.clone(),
        detail: format!("not a cosmo checkpoint manifest (truncated?): {e}"),
    })?;
    if v.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(CosmoError::Config {
            file,
            key: "format".into(),
            detail: format!("expected \"{FORMAT}\": not a cosmo checkpoint"),
        });
    }
    if v.get("version").and_then(|f| f.as_u64()) != Some(VERSION as u64) {
        return Err(CosmoError::Config {
            file,
            key: "version".into(),
            detail: format!("expected checkpoint version {VERSION}"),
        });
    }
    let m: Manifest = serde_path_to_error::deserialize(v).map_err(|e| {
        let key = match e.path().to_string() {
            p if p == "." => "(top level)".to_string(),
            p => p,
        };
        CosmoError::Config {
            file: file.clone(),
            key,
            detail: format!("malformed manifest: {}", e.inner()),
        }
    })?;
    let bad = |key: String, detail: String| CosmoError::Config {
        file: file.clone(),
        key,
        detail,
    };
    m.model_config
        .check()
        .map_err(|(k, d)| bad(format!("model_config.{k}"), d))?;
    for (key, entry) in [
        ("model", Some(&m.model)),
        ("optimizer", m.optimizer.as_ref()),
    ] {
        let Some(e) = entry else { continue };
        if Path::new(&e.name).file_name() != Some(std::ffi::OsStr::new(&e.name)) {
            return Err(bad(
                format!("{key}.name"),
                format!("{:?}: expected a file name beside the manifest", e.name),
            ));
        }
    }
    Ok(m)
}

struct SetIds {
    ids: Vec<u64>,
    next: usize,
}

impl ModuleMapper for SetIds {
    fn map_float<const D: usize>(&mut self, mut p: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if let Some(id) = self.ids.get(self.next) {
            p.id = ParamId::from(*id);
        }
        self.next += 1;
        p
    }
}

/// A loaded checkpoint.
pub struct Loaded<M> {
    pub model: M,
    pub optimizer: Option<ModuleOptimizer>,
    pub manifest: Manifest,
}

/// Refuses checkpoint `base` when its model config `got` is not `want`,
/// naming every differing key.
fn same_config(base: &Path, want: &NavModelConfig, got: &NavModelConfig) -> Result<(), CosmoError> {
    if want == got {
        return Ok(());
    }
    let as_map = |c: &NavModelConfig| match serde_json::to_value(c) {
        Ok(serde_json::Value::Object(m)) => m,
        _ => serde_json::Map::new(),
    };
    let (a, b) = (as_map(want), as_map(got));
    let diff: Vec<String> = a
        .iter()
        .filter(|(k, v)| b.get(k.as_str()) != Some(v))
        .map(|(k, v)| {
            format!(
                "{k} (run: {v}, checkpoint: {})",
                b.get(k.as_str()).cloned().unwrap_or_default()
            )
        })
        .collect();
    Err(CosmoError::Config {
        file: manifest_path(base).display().to_string(),
        key: "model_config".into(),
        detail: format!("checkpoint of a different model: {}", diff.join(", ")),
    })
}

/// Loads the navigation model of a checkpoint onto `device` (config from the manifest).
pub fn load_nav(
    base: &Path,
    expect: Option<&NavModelConfig>,
    device: &Device,
) -> Result<NavModel, CosmoError> {
    // The weights are read and checked before the model is allocated.
    let checked = read_verified(base, expect)?;
    let model = init_unseeded(|| checked.manifest.model_config.init(device));
    let phase = checked.manifest.state.get("phase");
    // Pretraining checkpoints hold the navigation model under `nav.`
    // beside the pretraining heads (see `PretrainModel`).
    let nav_of_pretrain = phase.and_then(serde_json::Value::as_str) == Some("pretrain");
    Ok(fill(checked, model, None, nav_of_pretrain)?.model)
}

/// Loads a checkpoint into `model` (freshly initialised with the same
/// structure), refusing one written for another model config (`expect`,
/// when given) or whose files are truncated or altered. The model gets the
/// parameter ids it was saved with, so the optimizer state lines up with it.
pub fn load<M: ModuleSnapshot>(
    base: &Path,
    expect: Option<&NavModelConfig>,
    model: M,
    fresh_optim: Option<ModuleOptimizer>,
) -> Result<Loaded<M>, CosmoError> {
    fill(read_verified(base, expect)?, model, fresh_optim, false)
}

/// A checkpoint's manifest and its weights, read and checked against it.
struct Verified {
    manifest: Manifest,
    manifest_path: PathBuf,
    model_bytes: Vec<u8>,
}

/// Reads checkpoint `base`'s manifest, refuses it when written for another
/// model config than `expect`, and reads its weights, checking their size
/// and hash.
fn read_verified(base: &Path, expect: Option<&NavModelConfig>) -> Result<Verified, CosmoError> {
    let manifest = read_manifest(base)?;
    if let Some(want) = expect {
        same_config(base, want, &manifest.model_config)?;
    }
    let manifest_path = manifest_path(base);
    let model_bytes = read_checked(&folder(&manifest_path), &manifest.model, "model weights")?;
    Ok(Verified {
        manifest,
        manifest_path,
        model_bytes,
    })
}

/// Fills `model` with a verified checkpoint's weights (and `fresh_optim`
/// with its optimizer state). `nav_of_pretrain`: `model` is the navigation
/// model inside a pretraining checkpoint; its parameter ids are not
/// restored (no optimizer goes with it).
fn fill<M: ModuleSnapshot>(
    checked: Verified,
    mut model: M,
    fresh_optim: Option<ModuleOptimizer>,
    nav_of_pretrain: bool,
) -> Result<Loaded<M>, CosmoError> {
    let Verified {
        manifest,
        manifest_path,
        model_bytes: mb,
    } = checked;
    let dir = folder(&manifest_path);
    let file = manifest_path.display().to_string();
    let mut store = SafetensorsStore::from_bytes(Some(mb));
    if nav_of_pretrain {
        store = store.with_key_remapping(r"^nav\.", "");
    }
    let model_file = dir.join(&manifest.model.name).display().to_string();
    let res = model.load_from(&mut store).map_err(|e| CosmoError::Load {
        file: model_file.clone(),
        detail: format!("unreadable safetensors: {e:?}"),
    })?;
    if !res.errors.is_empty() || !res.missing.is_empty() {
        return Err(CosmoError::Load {
            file: model_file,
            detail: format!(
                "weights do not fit the model: missing {:?}, errors {:?}",
                res.missing, res.errors
            ),
        });
    }
    if nav_of_pretrain {
        return Ok(Loaded {
            model,
            optimizer: fresh_optim,
            manifest,
        });
    }
    if manifest.param_ids.len() != param_ids(&model).len() {
        return Err(CosmoError::Config {
            file,
            key: "param_ids".into(),
            detail: format!("expected {} parameter ids", param_ids(&model).len()),
        });
    }
    let model = model.map(&mut SetIds {
        ids: manifest.param_ids.clone(),
        next: 0,
    });
    let optimizer = match (fresh_optim, &manifest.optimizer) {
        (Some(o), Some(entry)) => {
            let ob = read_checked(&dir, entry, "optimizer state")?;
            let path = dir.join(&entry.name).display().to_string();
            Some(
                o.from_bytes(burn::tensor::Bytes::from_bytes_vec(ob))
                    .map_err(|e| CosmoError::Load {
                        file: path,
                        detail: format!("unreadable optimizer state: {e:?}"),
                    })?,
            )
        }
        (o, _) => o,
    };
    Ok(Loaded {
        model,
        optimizer,
        manifest,
    })
}

#[cfg(test)]
mod tests {
    use super::is_data_file;

    #[test]
    fn data_files_belong_to_their_own_checkpoint_only() {
        for name in [
            "last.model.0123456789abcdef.safetensors",
            "last.optim.0123456789abcdef.bpk",
            "last.model.safetensors",
            "last.optim.bpk",
        ] {
            assert!(is_data_file("last", name), "{name}");
        }
        for name in [
            "pretrain_last.model.0123456789abcdef.safetensors",
            "last.json",
            "last.modelx.safetensors",
            "lastmodel.safetensors",
            "best.model.0123456789abcdef.safetensors",
            ".last.model.0123456789abcdef.safetensors.tmp12",
        ] {
            assert!(!is_data_file("last", name), "{name}");
        }
    }
}
