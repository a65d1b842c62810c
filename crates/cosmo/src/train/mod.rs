//! Training and evaluation: run presets, the environment-to-model adapter,
//! rollouts (teacher-forced, sampled, greedy), pretraining tasks, DAgger
//! fine-tuning, checkpoints with exact resume, logs, and the demo job.

pub mod adapter;
pub mod checkpoint;
pub mod data;
pub mod demo;
pub mod evaluate;
pub mod experiment;
pub mod failpoint;
pub mod log;
pub mod mixed;
pub mod mrc;
pub mod parallel;
pub mod pretrain;
pub mod reverie;
pub mod rng;
pub mod rollout;
pub mod run;
pub mod runconfig;
pub mod schedule;
pub mod trainer;
pub mod vocab;
