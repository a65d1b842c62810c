//! The arguments every subcommand spells the same way (one CLI vocabulary):
//!
//! - a dataset is `--data DIR`, a DUET-layout folder (layout in
//!   `vln::check`); where a command reads single files, `--connectivity`,
//!   `--annotations` and `--bboxes` override the folder's ([`DataArgs`]);
//!   `--task` is [`TaskArg`] everywhere;
//! - what a command writes is `--out PATH` (never one of its inputs:
//!   `crate::outputs::not_an_input`), and `--force` is what lets it
//!   overwrite what is there;
//! - `--json` prints the results as one JSON object on the last stdout
//!   line ([`JSON_HELP`]);
//! - run folders are `OUT/<run.name>` for `demo`, `train` and `pretrain`
//!   alike ([`run_folder`]);
//! - where the network computes is `--device` ([`DEVICE_HELP`]), overriding
//!   a preset's `run.device` (and `--devices` on the commands that train),
//!   and in what type its matrix products compute `--precision`
//!   ([`PRECISION_HELP`], `run.precision`).
//!
//! Renamed flags keep their old spelling as a hidden clap `alias` for one
//! release: `score --export`, `eval --submit` and `bench --export` are now
//! `--out`.

use std::path::{Path, PathBuf};

use anyhow::anyhow;

/// Help of every `--json` flag.
pub const JSON_HELP: &str = "Print the results as one JSON object, the last line on stdout, instead of the text (rates x100, as the text shows them)";

/// Help of every `--device` flag.
pub const DEVICE_HELP: &str = "Where the network computes: cpu (the fast path on a CPU), or with a binary built with `--features gpu`: vulkan, vulkan:N (the N-th discrete GPU), vulkan:cpu (a software driver such as Mesa's lavapipe), wgpu, wgpu:N, wgpu:cpu; with `--features torch` (PyTorch linked in): torch (PyTorch's CPU kernels), torch:cuda:N (the N-th CUDA device; torch:cuda is 0) [default: the preset's run.device, else cpu]";

/// `--device`, parsed by `cosmo::device::DeviceSpec`.
#[derive(clap::Args, Clone, Copy, Debug, Default)]
pub struct DeviceArg {
    #[arg(long, value_name = "DEVICE", help = DEVICE_HELP)]
    pub device: Option<cosmo::device::DeviceSpec>,
}

impl DeviceArg {
    /// The device a run preset ends up with: `--device` replaces the
    /// preset's `run.device` and its data-parallel `run.devices`.
    pub fn apply(self, cfg: &mut cosmo::train::runconfig::RunConfig) {
        if let Some(d) = self.device {
            cfg.run.device = d;
            cfg.run.devices.clear();
        }
    }

    /// The device, opened (an error naming the feature or the driver).
    pub fn open(self) -> anyhow::Result<cosmo::burn::prelude::Device> {
        Ok(self.device.unwrap_or_default().open()?)
    }
}

/// Help of every `--precision` flag.
pub const PRECISION_HELP: &str = "What the matrix products compute in: f32, or f16 or bf16 with the weights and everything else (LayerNorm, softmax, the scan, the loss) in f32, as PyTorch's autocast does; f16 trains with a dynamic loss scale. A device without the type's arithmetic is an error (bf16 on Vulkan; f16 and bf16 on the CPU compute but gain no speed there) [default: the preset's run.precision, else f32]";

/// `--precision`, parsed by `cosmo::precision::Precision`.
#[derive(clap::Args, Clone, Copy, Debug, Default)]
pub struct PrecisionArg {
    #[arg(long, value_name = "TYPE", help = PRECISION_HELP)]
    pub precision: Option<cosmo::precision::Precision>,
}

impl PrecisionArg {
    /// `--precision` replaces the preset's `run.precision`.
    pub fn apply(self, cfg: &mut cosmo::train::runconfig::RunConfig) {
        if let Some(p) = self.precision {
            cfg.run.precision = p;
        }
    }

    /// The precision where no preset is read (f32 by default).
    pub fn get(self) -> cosmo::precision::Precision {
        self.precision.unwrap_or_default()
    }
}

/// `--devices`, on the commands that train.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct DevicesArg {
    /// Data-parallel training, devices comma-separated (vulkan:0,vulkan:1):
    /// each step's batch is split into one share per device, the shares run
    /// side by side, and their gradients are averaged on the first device,
    /// which holds the optimizer and evaluates. Each share's loss is
    /// averaged over its own rows, as in a data-parallel DUET run
    /// [default: the preset's run.devices, else --device alone]
    #[arg(
        long,
        value_name = "DEVICES",
        value_delimiter = ',',
        conflicts_with = "device"
    )]
    pub devices: Vec<cosmo::device::DeviceSpec>,
}

impl DevicesArg {
    /// Sets the preset's `run.devices` (and so `run.device`, their first)
    /// and checks the batches can be split over them; `file`: the preset.
    pub fn apply(
        &self,
        cfg: &mut cosmo::train::runconfig::RunConfig,
        file: &Path,
    ) -> anyhow::Result<()> {
        if let Some(first) = self.devices.first() {
            cfg.run.device = *first;
            cfg.run.devices = self.devices.clone();
            cfg.check().map_err(|(key, detail)| {
                anyhow!("{}: {key} (with --devices): {detail}", file.display())
            })?;
        }
        Ok(())
    }
}

/// Help of a dataset folder read whole.
const DATA_HELP: &str = "Dataset folder in the DUET layout: connectivity/ (or matterport/connectivity/), R2R/, REVERIE/, features/ (see `cosmo data check`)";

/// Help of `--connectivity`.
const CONNECTIVITY_HELP: &str = "Directory of <scan>_connectivity.json files [default with --data: DIR/connectivity, else DIR/matterport/connectivity]";

/// Help of `--annotations`.
const ANNOTATIONS_HELP: &str = "Annotation file holding the ground truth (R2R_<split>.json, REVERIE_<split>.json) [default with --data: DIR/R2R/R2R_<split>.json or DIR/REVERIE/REVERIE_<split>.json, or their _enc.json]";

/// The benchmark a command reads or scores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TaskArg {
    /// Room-to-Room: reach the viewpoint the instruction describes.
    R2r,
    /// REVERIE: reach the object the instruction names (needs BBoxes).
    Reverie,
}

impl From<TaskArg> for vln::metrics::ground_truth::Task {
    fn from(t: TaskArg) -> Self {
        match t {
            TaskArg::R2r => Self::R2r,
            TaskArg::Reverie => Self::Reverie,
        }
    }
}

/// A dataset folder read whole (`baseline`, `data check`).
#[derive(clap::Args, Debug)]
pub struct DataDir {
    #[arg(long, value_name = "DIR", help = DATA_HELP)]
    pub data: PathBuf,
}

/// The navigation graphs alone: `--data DIR` or `--connectivity DIR`.
#[derive(clap::Args, Debug)]
pub struct GraphArgs {
    #[arg(long, value_name = "DIR", help = DATA_HELP)]
    pub data: Option<PathBuf>,
    #[arg(long, value_name = "DIR", required_unless_present = "data", help = CONNECTIVITY_HELP)]
    pub connectivity: Option<PathBuf>,
}

impl GraphArgs {
    pub fn connectivity(&self) -> anyhow::Result<PathBuf> {
        connectivity(self.data.as_deref(), self.connectivity.as_deref())
    }
}

/// A dataset read file by file: `--data DIR` (with `--split`), each file
/// overridable; without `--data`, `--connectivity` and `--annotations` are
/// required (a usage error otherwise).
#[derive(clap::Args, Debug)]
pub struct DataArgs {
    /// Dataset folder in the DUET layout: connectivity/ (or
    /// matterport/connectivity/), R2R/, REVERIE/ (see `cosmo data check`);
    /// --connectivity, --annotations and --bboxes override its files.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// With --data: the split whose annotation file is read (train,
    /// val_seen, val_unseen, test).
    #[arg(long, value_name = "SPLIT", default_value = "val_unseen")]
    pub split: String,
    #[arg(long, value_name = "DIR", required_unless_present = "data", help = CONNECTIVITY_HELP)]
    pub connectivity: Option<PathBuf>,
    #[arg(long, value_name = "FILE", required_unless_present = "data", help = ANNOTATIONS_HELP)]
    pub annotations: Option<PathBuf>,
    /// REVERIE: BBox directory or merged BBoxes.json (goal viewpoints of the
    /// objects) [default with --data: DIR/REVERIE/BBoxes.json, else
    /// DIR/REVERIE/BBox/].
    #[arg(long, value_name = "PATH")]
    pub bboxes: Option<PathBuf>,
}

/// The dataset files a command reads, resolved.
#[derive(Debug)]
pub struct DataFiles {
    pub connectivity: PathBuf,
    pub annotations: PathBuf,
    pub bboxes: Option<PathBuf>,
    /// How messages name the annotations (`--annotations`, or the --data file).
    pub annotations_flag: String,
    pub bboxes_flag: String,
}

impl DataFiles {
    /// The input files, named as `crate::outputs::not_an_input` wants them.
    pub fn inputs(&self) -> Vec<(&str, &Path)> {
        let mut v = vec![(self.annotations_flag.as_str(), self.annotations.as_path())];
        if let Some(b) = &self.bboxes {
            v.push((self.bboxes_flag.as_str(), b.as_path()));
        }
        v
    }
}

impl DataArgs {
    /// The files to read; `task` picks the annotation file of --data.
    pub fn resolve(&self, task: TaskArg) -> anyhow::Result<DataFiles> {
        let connectivity = connectivity(self.data.as_deref(), self.connectivity.as_deref())?;
        let (annotations, annotations_flag) = match (&self.annotations, &self.data) {
            (Some(a), _) => (a.clone(), "--annotations".to_string()),
            (None, Some(dir)) => {
                let t: vln::metrics::ground_truth::Task = task.into();
                let name = vln::annotations::task_dir(t);
                let file =
                    vln::annotations::annotation_file(dir, t, &self.split).ok_or_else(|| {
                        anyhow!(
                            "{}: no {name}/{name}_{split}.json (nor {name}_{split}_enc.json) in this --data folder; pass --annotations FILE, another --split or another --task",
                            dir.display(),
                            split = self.split
                        )
                    })?;
                (file, "the --data annotations".to_string())
            }
            (None, None) => unreachable!("clap requires --annotations without --data"),
        };
        let (bboxes, bboxes_flag) = match (&self.bboxes, &self.data) {
            (Some(b), _) => (Some(b.clone()), "--bboxes".to_string()),
            (None, Some(dir)) => (
                vln::annotations::bbox_source(dir),
                "the --data BBoxes".to_string(),
            ),
            (None, None) => (None, "--bboxes".to_string()),
        };
        Ok(DataFiles {
            connectivity,
            annotations,
            bboxes,
            annotations_flag,
            bboxes_flag,
        })
    }
}

/// `--connectivity`, else the connectivity folder of `--data`.
fn connectivity(data: Option<&Path>, conn: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(c) = conn {
        return Ok(c.to_path_buf());
    }
    let dir = data.expect("clap requires --connectivity without --data");
    vln::check::connectivity_dir(dir).ok_or_else(|| {
        anyhow!(
            "{}: no connectivity/ (nor matterport/connectivity/) in this --data folder; pass --connectivity DIR",
            dir.display()
        )
    })
}

/// The run folder of a preset run: `out/<run.name>` when `--out` names a
/// runs folder (the naming `cosmo demo --out` uses for its agents), else
/// the preset's own `run.out_dir`.
pub fn run_folder(cfg: &mut cosmo::train::runconfig::RunConfig, out: Option<&Path>) {
    if let Some(out) = out {
        cfg.run.out_dir = out.join(&cfg.run.name);
    }
}

/// A training phase as `--json` prints it.
pub fn phase_json(p: &cosmo::train::trainer::PhaseSummary) -> serde_json::Value {
    serde_json::json!({
        "steps": p.steps, "seconds": p.seconds, "samples_per_s": p.samples_per_s(),
    })
}

/// A greedy evaluation as `--json` prints it: the metrics its text line
/// shows (REVERIE: by the target's goal viewpoints, with the R2R metrics
/// against the annotated path under `path`), rates x100.
pub fn eval_json(r: &cosmo::train::evaluate::EvalResult) -> serde_json::Value {
    let mut v = match &r.reverie {
        Some(m) => {
            let mut v = serde_json::json!(m);
            v["task"] = "reverie".into();
            v["path"] = serde_json::json!(r.means);
            v
        }
        None => {
            let mut v = serde_json::json!(r.means);
            v["task"] = "r2r".into();
            v
        }
    };
    v["split"] = r.split.clone().into();
    v["episodes"] = r.episodes.into();
    v["episodes_per_s"] = r.episodes_per_s().into();
    v
}
