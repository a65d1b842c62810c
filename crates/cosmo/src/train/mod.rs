//! Training and evaluation: run presets, the environment-to-model adapter,
//! rollouts (teacher-forced, sampled, greedy), pretraining tasks, DAgger
//! fine-tuning, checkpoints with exact resume, logs, and the demo job.

pub mod adapter;
pub mod checkpoint;
pub mod data;
pub mod log;
pub mod rng;
pub mod rollout;
pub mod runconfig;
pub mod schedule;
pub mod vocab;
