//! R2R and REVERIE annotation files (DESIGN §2) as episodes and as the
//! per-instruction items the trainer and evaluator iterate over.
//!
//! Accepted: raw R2R (`R2R_<split>.json`), DUET's `R2R_<split>_enc.json`
//! (adds `instr_encodings`), REVERIE v2 (`REVERIE_<split>.json`; the test
//! split has neither `path_id` nor `objId`). Instruction ids are
//! `"<path_id>_<j>"` (R2R) and `"<id>_<j>"` (REVERIE, id = `"<path_id>_<objId>"`).
//! REVERIE goal sets come from BBox annotations via [`Obj2Vps`].

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

pub use crate::metrics::bbox::Obj2Vps;
pub use crate::metrics::ground_truth::Task;

use crate::error::{Error, Result};
use crate::tokenizer::InstrTokenizer;

/// The four standard splits, in file-name spelling.
pub const SPLITS: [&str; 4] = ["train", "val_seen", "val_unseen", "test"];

/// One annotated path with its (usually three) instructions.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// R2R: `path_id`; REVERIE: `id` (`"<path_id>_<objId>"`, or a bare
    /// number on the test split). Instruction j is `"<base_id>_<j>"`.
    pub base_id: String,
    pub path_id: Option<String>,
    pub scan: String,
    /// Reference path (test splits: the start viewpoint only).
    pub path: Vec<String>,
    /// Initial heading, radians.
    pub heading: f64,
    /// R2R's `distance` field (the path length), when present.
    pub distance: Option<f64>,
    /// REVERIE target object id.
    pub obj_id: Option<String>,
    pub instructions: Vec<String>,
    /// DUET's `instr_encodings`, when the file has them.
    pub encodings: Option<Vec<Vec<u32>>>,
}

/// One instruction: what an episode of navigation starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct InstrItem {
    pub instr_id: String,
    pub scan: String,
    pub path: Vec<String>,
    pub heading: f64,
    pub obj_id: Option<String>,
    pub instruction: String,
    /// `[CLS] .. [SEP]` token ids, at most the tokenizer's max_len.
    pub instr_encoding: Vec<u32>,
    /// Where the episode may end: R2R the path's last viewpoint; REVERIE the
    /// target object's goal viewpoints (obj2vps) when BBoxes were given,
    /// else the path's last viewpoint.
    pub goals: Vec<String>,
}

#[derive(Deserialize)]
struct RawEpisode {
    #[serde(default)]
    id: Option<Value>,
    #[serde(default)]
    path_id: Option<Value>,
    scan: String,
    path: Vec<String>,
    #[serde(default)]
    heading: Option<f64>,
    #[serde(default)]
    distance: Option<f64>,
    #[serde(default, rename = "objId")]
    obj_id: Option<Value>,
    #[serde(default)]
    instructions: Option<Vec<String>>,
    #[serde(default)]
    instr_encodings: Option<Vec<Vec<u32>>>,
}

fn id_text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

/// Reads one annotation file of `task`.
pub fn load_episodes(task: Task, file: &Path) -> Result<Vec<Episode>> {
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    parse_episodes(task, file, &text)
}

/// Parses annotation text; `file` names the source in errors.
pub fn parse_episodes(task: Task, file: &Path, text: &str) -> Result<Vec<Episode>> {
    let raw: Vec<RawEpisode> = crate::error::parse_json(file, text)?;
    let mut seen = std::collections::HashSet::new();
    raw.into_iter()
        .enumerate()
        .map(|(k, r)| {
            let path_id = r.path_id.as_ref().and_then(id_text);
            let (field, base) = match task {
                Task::R2r => ("path_id", path_id.clone()),
                Task::Reverie => ("id", r.id.as_ref().and_then(id_text)),
            };
            let base_id = base.ok_or_else(|| {
                Error::invalid(
                    file,
                    format!("item #{k} field {field}"),
                    "expected a string or number id",
                )
            })?;
            if !seen.insert(base_id.clone()) {
                return Err(Error::invalid(
                    file,
                    format!("{field} {base_id}"),
                    "duplicate id",
                ));
            }
            let at = |f: &str| format!("{field} {base_id} field {f}");
            if r.path.is_empty() {
                return Err(Error::invalid(
                    file,
                    at("path"),
                    "expected at least one viewpoint",
                ));
            }
            let heading = r.heading.ok_or_else(|| {
                Error::invalid(file, at("heading"), "expected a number (radians)")
            })?;
            let instructions = r.instructions.unwrap_or_default();
            if let Some(enc) = &r.instr_encodings {
                if let Some((j, e)) = enc.iter().enumerate().find(|(_, e)| e.len() < 2) {
                    return Err(Error::invalid(
                        file,
                        at(&format!("instr_encodings[{j}]")),
                        format!("{} ids: expected [CLS] .. [SEP], at least 2", e.len()),
                    ));
                }
                if enc.is_empty() && instructions.is_empty() {
                    return Err(Error::invalid(
                        file,
                        at("instr_encodings"),
                        "expected a non-empty list of encodings",
                    ));
                }
                if !instructions.is_empty() && enc.len() != instructions.len() {
                    return Err(Error::invalid(
                        file,
                        at("instr_encodings"),
                        format!(
                            "{} encodings for {} instructions",
                            enc.len(),
                            instructions.len()
                        ),
                    ));
                }
            } else if instructions.is_empty() {
                return Err(Error::invalid(
                    file,
                    at("instructions"),
                    "expected a non-empty list of instructions",
                ));
            }
            Ok(Episode {
                base_id,
                path_id,
                scan: r.scan,
                path: r.path,
                heading,
                distance: r.distance,
                obj_id: r.obj_id.as_ref().and_then(id_text),
                instructions,
                encodings: r.instr_encodings,
            })
        })
        .collect()
}

impl Episode {
    pub fn num_instructions(&self) -> usize {
        self.encodings
            .as_ref()
            .map_or(self.instructions.len(), Vec::len)
    }
}

/// Expands episodes into instruction items. Ids come from the file's
/// `instr_encodings` (cut to `tok`'s max_len, keeping the final `[SEP]`) when
/// present, else from `tok`. REVERIE goals come from `obj2vps` when given.
pub fn instr_items(
    episodes: &[Episode],
    tok: Option<&InstrTokenizer>,
    obj2vps: Option<&Obj2Vps>,
    file: &Path,
) -> Result<Vec<InstrItem>> {
    // Tokenise everything that needs it in one parallel batch.
    let texts: Vec<&str> = episodes
        .iter()
        .filter(|e| e.encodings.is_none())
        .flat_map(|e| e.instructions.iter().map(String::as_str))
        .collect();
    let mut fresh = match (texts.is_empty(), tok) {
        (true, _) => Vec::new(),
        (false, Some(t)) => t.encode_batch(&texts)?,
        (false, None) => {
            return Err(Error::invalid(
                file,
                "instr_encodings",
                "file has no encodings and no tokenizer was given",
            ))
        }
    }
    .into_iter();
    let max_len = tok.map_or(crate::tokenizer::MAX_INSTR_LEN, InstrTokenizer::max_len);
    let mut out = Vec::with_capacity(episodes.iter().map(Episode::num_instructions).sum());
    for e in episodes {
        let goals = match (&e.obj_id, obj2vps) {
            (Some(o), Some(m)) => m
                .goals(&e.scan, o)
                .map(<[String]>::to_vec)
                .unwrap_or_default(),
            _ => vec![e.path.last().expect("non-empty path").clone()],
        };
        for j in 0..e.num_instructions() {
            let instr_encoding = match &e.encodings {
                Some(enc) => truncate(enc[j].clone(), max_len),
                None => fresh.next().expect("one encoding per instruction"),
            };
            out.push(InstrItem {
                instr_id: format!("{}_{j}", e.base_id),
                scan: e.scan.clone(),
                path: e.path.clone(),
                heading: e.heading,
                obj_id: e.obj_id.clone(),
                instruction: e.instructions.get(j).cloned().unwrap_or_default(),
                instr_encoding,
                goals: goals.clone(),
            });
        }
    }
    Ok(out)
}

/// Cuts stored encodings to `max_len` ids, keeping the trailing [SEP] as HF
/// truncation does.
fn truncate(mut ids: Vec<u32>, max_len: usize) -> Vec<u32> {
    if ids.len() > max_len {
        let last = *ids.last().expect("non-empty");
        ids.truncate(max_len);
        ids[max_len - 1] = last;
    }
    ids
}

/// The annotation file of `task`/`split` under a dataset folder (layout in
/// `crate::check`): `R2R/R2R_<split>.json`, else `R2R/R2R_<split>_enc.json`;
/// `REVERIE/REVERIE_<split>.json`, else `_enc`.
pub fn annotation_file(dir: &Path, task: Task, split: &str) -> Option<PathBuf> {
    let name = task_dir(task);
    [
        format!("{name}_{split}.json"),
        format!("{name}_{split}_enc.json"),
    ]
    .into_iter()
    .map(|f| dir.join(name).join(f))
    .find(|p| p.is_file())
}

pub fn task_dir(task: Task) -> &'static str {
    match task {
        Task::R2r => "R2R",
        Task::Reverie => "REVERIE",
    }
}

/// The REVERIE BBox source under a dataset folder: merged
/// `REVERIE/BBoxes.json` if present, else the `REVERIE/BBox/` directory.
pub fn bbox_source(dir: &Path) -> Option<PathBuf> {
    let merged = dir.join("REVERIE").join("BBoxes.json");
    let per_vp = dir.join("REVERIE").join("BBox");
    [merged, per_vp].into_iter().find(|p| p.exists())
}

/// One split of a dataset folder, ready to iterate.
#[derive(Debug)]
pub struct SplitData {
    pub task: Task,
    pub split: String,
    pub file: PathBuf,
    pub episodes: Vec<Episode>,
    pub items: Vec<InstrItem>,
}

/// Loads `task`/`split` from a dataset folder, tokenising with `tok` and
/// (REVERIE) taking goal sets from `obj2vps`.
pub fn load_split(
    dir: &Path,
    task: Task,
    split: &str,
    tok: Option<&InstrTokenizer>,
    obj2vps: Option<&Obj2Vps>,
) -> Result<SplitData> {
    let file = annotation_file(dir, task, split).ok_or_else(|| {
        let name = task_dir(task);
        Error::invalid(
            dir.join(name),
            format!("{name}_{split}.json"),
            format!("missing annotation file (also looked for {name}_{split}_enc.json)"),
        )
    })?;
    let episodes = load_episodes(task, &file)?;
    let items = instr_items(&episodes, tok, obj2vps, &file)?;
    Ok(SplitData {
        task,
        split: split.to_string(),
        file,
        episodes,
        items,
    })
}
