//! Rollouts of a batch of episodes through the environment: teacher-forced
//! (follow the expert), sampled (follow the policy's own distribution, as
//! DUET's "sample" feedback) and greedy (evaluation). Training rollouts
//! score every step against the expert's action at the state actually
//! reached (DAgger-style labels).

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

use vln::env::NavEnv;
use vln::expert::Action;

use crate::error::CosmoError;
use crate::model::NavModel;

use super::adapter::{step_inputs, text_batch, VisitSteps};
use super::data::{vln_err, NavData, NavItem};
use super::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feedback {
    Teacher,
    Sample,
    Greedy,
}

pub struct Rollout {
    /// Sum over steps of the mean cross-entropy of the active rows (None for greedy).
    pub loss: Option<Tensor<1>>,
    /// The finished environment (trajectories, predictions).
    pub env: NavEnv,
    /// Row-steps scored, and how many of them the policy's argmax matched the expert.
    pub decisions: usize,
    pub agree: usize,
}

fn action_of(token: usize) -> Action {
    if token == 0 {
        Action::Stop
    } else {
        Action::MoveTo(token - 1)
    }
}

fn token_of(a: Action) -> usize {
    match a {
        Action::Stop => 0,
        Action::MoveTo(m) => m + 1,
    }
}

/// Runs one batch of episodes to the end.
pub fn rollout(
    model: &NavModel,
    data: &NavData,
    items: &[&NavItem],
    feedback: Feedback,
    max_actions: usize,
    rng: &mut Rng,
    device: &Device,
) -> Result<Rollout, CosmoError> {
    let b = items.len();
    let specs = items.iter().map(|it| data.spec(it)).collect();
    let mut env = NavEnv::new(&data.conn, specs).map_err(vln_err)?;
    let tokens: Vec<&[u32]> = items.iter().map(|it| it.tokens.as_slice()).collect();
    let mut state = model.begin_episode(&text_batch(&tokens), device)?;
    let mut visits = vec![VisitSteps::default(); b];
    let max_step_id = model.step_embedding.weight.dims()[0] - 1;
    let mut loss: Option<Tensor<1>> = None;
    let (mut decisions, mut agree) = (0, 0);
    for t in 0..max_actions {
        if env.all_done() {
            break;
        }
        let active: Vec<bool> = env.episodes().iter().map(|e| !e.done()).collect();
        for (r, e) in env.episodes().iter().enumerate() {
            visits[r].mark(e.map().current(), t + 1);
        }
        let (pano, map) = {
            let obs = env.observe();
            step_inputs(data, &obs, &visits, max_step_id)
        };
        let out = model.step(&mut state, &pano, &map)?;
        let g = map.tokens;
        let scores: Vec<f32> = out
            .fused
            .clone()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .expect("f32 scores");
        let valid: Vec<bool> = out
            .fused_mask
            .clone()
            .into_data()
            .try_to_vec::<bool>()
            .expect("bool mask");
        let experts = if feedback == Feedback::Greedy {
            vec![Action::Stop; b]
        } else {
            env.expert_actions()
        };
        let mut actions = Vec::with_capacity(b);
        for r in 0..b {
            let row = &scores[r * g..(r + 1) * g];
            let ok = &valid[r * g..(r + 1) * g];
            let argmax = (0..g)
                .filter(|&k| ok[k])
                .max_by(|&i, &j| row[i].total_cmp(&row[j]))
                .unwrap_or(0);
            let chosen = match feedback {
                Feedback::Teacher => token_of(experts[r]),
                Feedback::Greedy => argmax,
                Feedback::Sample => {
                    let m = row
                        .iter()
                        .zip(ok)
                        .filter(|(_, o)| **o)
                        .map(|(s, _)| *s)
                        .fold(f32::NEG_INFINITY, f32::max);
                    let w: Vec<f64> = (0..g)
                        .map(|k| {
                            if ok[k] {
                                ((row[k] - m) as f64).exp()
                            } else {
                                0.0
                            }
                        })
                        .collect();
                    rng.weighted(&w)
                }
            };
            if active[r] && feedback != Feedback::Greedy {
                decisions += 1;
                agree += (argmax == token_of(experts[r])) as usize;
            }
            actions.push(action_of(chosen));
        }
        if feedback != Feedback::Greedy {
            let n_active = active.iter().filter(|a| **a).count();
            if n_active > 0 {
                let targets: Vec<i64> = experts.iter().map(|a| token_of(*a) as i64).collect();
                let weights: Vec<f32> = active
                    .iter()
                    .map(|a| if *a { 1.0 / n_active as f32 } else { 0.0 })
                    .collect();
                let tgt = Tensor::<1, Int>::from_data(TensorData::new(targets, [b]), device)
                    .reshape([b, 1]);
                let w = Tensor::<1>::from_data(TensorData::new(weights, [b]), device);
                let nll = log_softmax(out.fused, 1).gather(1, tgt).reshape([b]).neg();
                let step_loss = (nll * w).sum();
                loss = Some(match loss {
                    None => step_loss,
                    Some(l) => l + step_loss,
                });
            }
        }
        env.step(&actions).map_err(vln_err)?;
    }
    Ok(Rollout {
        loss,
        env,
        decisions,
        agree,
    })
}
