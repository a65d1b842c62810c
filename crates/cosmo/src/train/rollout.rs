//! Rollouts of a batch of episodes through the environment: teacher-forced
//! (follow the expert), sampled (follow the policy's own distribution, as
//! DUET's "sample" feedback) and greedy (evaluation). Training rollouts
//! score every step against the expert's action at the state actually
//! reached (DAgger-style labels). With REVERIE data and the OG head, a
//! rollout also scores object grounding and predicts each episode's object.

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

use vln::env::NavEnv;
use vln::expert::Action;
use vln::geometry::NUM_VIEWS;

use crate::error::CosmoError;
use crate::model::NavModel;

use super::adapter::{step_inputs_objects, text_batch, VisitSteps};
use super::data::{vln_err, NavData, NavItem};
use super::rng::Rng;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Feedback {
    Teacher,
    Sample,
    Greedy,
}

/// Where a training rollout scores object grounding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum OgLoss {
    #[default]
    Off,
    /// DUET's fine-tuning rule: every step at which the agent stands on one
    /// of the target's goal viewpoints and the target is among its objects.
    AtGoals,
    /// OG pretraining: the step at which the (teacher-forced) expert stops,
    /// i.e. the path's final viewpoint.
    AtStop,
}

pub struct Rollout {
    /// Sum over steps of the mean cross-entropy of the active rows (None for greedy).
    pub loss: Option<Tensor<1>>,
    /// The finished environment (trajectories, predictions).
    pub env: NavEnv,
    /// Row-steps scored, and how many of them the policy's argmax matched the expert.
    pub decisions: usize,
    pub agree: usize,
    /// Sum over scored steps of the OG cross-entropy, divided by the batch
    /// size (DUET's normalisation); None when nothing was scored.
    pub og_loss: Option<Tensor<1>>,
    /// OG targets scored, and how many the argmax object matched.
    pub og_targets: usize,
    pub og_correct: usize,
    /// Per episode: the highest-scoring object at its final viewpoint
    /// (None without the OG head or objects there).
    pub pred_objs: Vec<Option<String>>,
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

/// Runs one batch of episodes to the end (no OG loss).
pub fn rollout(
    model: &NavModel,
    data: &NavData,
    items: &[&NavItem],
    feedback: Feedback,
    max_actions: usize,
    rng: &mut Rng,
    device: &Device,
) -> Result<Rollout, CosmoError> {
    rollout_og(
        model,
        data,
        items,
        feedback,
        max_actions,
        OgLoss::Off,
        rng,
        device,
    )
}

/// Host copy of a float tensor.
fn host(t: &Tensor<2>) -> Vec<f32> {
    t.clone()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("f32 scores")
}

/// Index of the best object token of row `r` (tokens `NUM_VIEWS..`), if any.
fn best_object(scores: &[f32], v: usize, r: usize, n: usize) -> Option<usize> {
    let row = &scores[r * v + NUM_VIEWS..r * v + NUM_VIEWS + n];
    (0..n).max_by(|&i, &j| row[i].total_cmp(&row[j]))
}

/// [`rollout`] with object grounding scored as `og` says.
#[allow(clippy::too_many_arguments)]
pub fn rollout_og(
    model: &NavModel,
    data: &NavData,
    items: &[&NavItem],
    feedback: Feedback,
    max_actions: usize,
    og: OgLoss,
    rng: &mut Rng,
    device: &Device,
) -> Result<Rollout, CosmoError> {
    let b = items.len();
    let specs = items.iter().map(|it| data.spec(it)).collect();
    let mut env = NavEnv::new(&data.conn, specs).map_err(vln_err)?;
    let tokens: Vec<&[u32]> = items.iter().map(|it| it.tokens.as_slice()).collect();
    let mut state = model.begin_episode(&text_batch(&tokens, data.specials.pad), device)?;
    let mut visits = vec![VisitSteps::default(); b];
    let max_step_id = model.step_embedding.weight.dims()[0] - 1;
    let mut loss: Option<Tensor<1>> = None;
    let (mut decisions, mut agree) = (0, 0);
    let mut og_loss: Option<Tensor<1>> = None;
    let (mut og_targets, mut og_correct) = (0, 0);
    // Per row: (viewpoint, best object there) of the last observed step.
    let mut seen_obj: Vec<Option<(usize, Option<String>)>> = vec![None; b];
    let mut steps_run = 0;
    for t in 0..max_actions {
        if env.all_done() {
            break;
        }
        let active: Vec<bool> = env.episodes().iter().map(|e| !e.done()).collect();
        for (r, e) in env.episodes().iter().enumerate() {
            visits[r].mark(e.map().current(), t + 1);
        }
        let (pano, map, objects, vps) = {
            let obs = env.observe();
            let vps: Vec<usize> = obs.iter().map(|o| o.vp).collect();
            let (p, m, o) = step_inputs_objects(data, &obs, &visits, max_step_id)?;
            (p, m, o, vps)
        };
        let out = model.step(&mut state, &pano, &map)?;
        steps_run = t + 1;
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
        if let Some(obj_scores) = &out.objects {
            let v = pano.tokens;
            let os = host(obj_scores);
            let mut tgt = vec![0i64; b];
            let mut w = vec![0f32; b];
            let mut any = false;
            for r in 0..b {
                let Some(objs) = &objects[r] else { continue };
                let best = best_object(&os, v, r, objs.len());
                if active[r] {
                    seen_obj[r] = Some((vps[r], best.map(|j| objs.obj_ids[j].clone())));
                }
                let Some(target) = items[r].target.as_ref() else {
                    continue;
                };
                let scored = active[r]
                    && feedback != Feedback::Greedy
                    && match og {
                        OgLoss::Off => false,
                        OgLoss::AtGoals => target.goals.contains(&vps[r]),
                        OgLoss::AtStop => experts[r] == Action::Stop,
                    };
                if !scored {
                    continue;
                }
                // Only objects the features list can be grounded.
                if let Some(j) = objs.obj_ids.iter().position(|o| *o == target.obj_id) {
                    tgt[r] = (NUM_VIEWS + j) as i64;
                    w[r] = 1.0 / b as f32;
                    any = true;
                    og_targets += 1;
                    og_correct += (best == Some(j)) as usize;
                }
            }
            if any {
                let tgt =
                    Tensor::<1, Int>::from_data(TensorData::new(tgt, [b]), device).reshape([b, 1]);
                let w = Tensor::<1>::from_data(TensorData::new(w, [b]), device);
                let nll = log_softmax(obj_scores.clone(), 1)
                    .gather(1, tgt)
                    .reshape([b])
                    .neg();
                let step_loss = (nll * w).sum();
                og_loss = Some(match og_loss {
                    None => step_loss,
                    Some(l) => l + step_loss,
                });
            }
        }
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
    // Episodes that ended by moving (out of actions, map exhausted) stand on
    // a viewpoint never scored: one more observation grounds the object there.
    let unseen = |seen: &[Option<(usize, Option<String>)>], env: &NavEnv| -> bool {
        env.episodes().iter().zip(seen).any(|(e, s)| {
            let last = e.trajectory().last().expect("non-empty").0;
            s.as_ref().is_some_and(|(vp, _)| *vp != last)
        })
    };
    if feedback == Feedback::Greedy && model.og_head.is_some() && unseen(&seen_obj, &env) {
        for (r, e) in env.episodes().iter().enumerate() {
            visits[r].mark(e.map().current(), steps_run + 1);
        }
        let obs = env.observe();
        let (pano, map, objects) = step_inputs_objects(data, &obs, &visits, max_step_id)?;
        let out = model.step(&mut state, &pano, &map)?;
        if let Some(obj_scores) = &out.objects {
            let os = host(obj_scores);
            for (r, o) in obs.iter().enumerate() {
                if let (Some(objs), Some((vp, _))) = (&objects[r], &seen_obj[r]) {
                    if *vp != o.vp {
                        let best = best_object(&os, pano.tokens, r, objs.len());
                        seen_obj[r] = Some((o.vp, best.map(|j| objs.obj_ids[j].clone())));
                    }
                }
            }
        }
    }
    let pred_objs = seen_obj
        .into_iter()
        .map(|s| s.and_then(|(_, o)| o))
        .collect();
    Ok(Rollout {
        loss,
        env,
        decisions,
        agree,
        og_loss,
        og_targets,
        og_correct,
        pred_objs,
    })
}
