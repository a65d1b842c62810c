//! Rollouts of a batch of episodes through the environment: teacher-forced
//! (follow the expert), sampled (follow the policy's own distribution, as
//! DUET's "sample" feedback) and greedy (evaluation). Training rollouts
//! score every step against the expert's action at the state actually
//! reached (DAgger-style labels). A greedy episode ends as DUET's do: at
//! the visited node with the highest stop probability, walking back to it
//! when the agent stopped (or ran out of actions) elsewhere. With REVERIE
//! data and the OG head, a rollout also scores object grounding and
//! predicts each episode's object. Greedy decoding is [`Greedy`], a step
//! at a time, so a loop that steps its own environment (the Python
//! `Agent`) decodes exactly as [`rollout`] does.

use std::sync::Arc;

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

use vln::batch::{text_batch, EpisodeMemory, StepInputs, VpObjects};
use vln::env::{NavEnv, Observation};
use vln::expert::{expert_action, Action};
use vln::geometry::NUM_VIEWS;

use crate::error::CosmoError;
use crate::model::{EpisodeState, NavModel};

use super::adapter::step_inputs;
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
    /// Over the scored row-steps: the sum of the policy's entropy (nats),
    /// and how many took another action than the expert's (a sampled
    /// rollout's exploration; a teacher-forced one's detours).
    pub entropy: f64,
    pub off_expert: usize,
    /// Sum over scored steps of the OG cross-entropy, divided by the batch
    /// size (DUET's normalisation); None when nothing was scored.
    pub og_loss: Option<Tensor<1>>,
    /// OG targets scored, and how many the argmax object matched.
    pub og_targets: usize,
    pub og_correct: usize,
    /// Per episode: the highest-scoring object at its final viewpoint
    /// (greedy: where DUET's end rule put it; None without the OG head or
    /// objects there).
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

/// Host copy of a mask; read as integers, as a GPU stores bools as u32.
fn host_mask(t: &Tensor<2, Bool>) -> Vec<bool> {
    t.clone()
        .int()
        .into_data()
        .iter::<i64>()
        .map(|v| v != 0)
        .collect()
}

/// Softmax probability of the stop token (index 0) over a row's valid tokens.
fn stop_prob(row: &[f32], ok: &[bool]) -> f32 {
    let valid = || row.iter().zip(ok).filter(|(_, o)| **o).map(|(s, _)| *s);
    let m = valid_max(row, ok);
    let z: f32 = valid().map(|s| (s - m).exp()).sum();
    if ok[0] {
        (row[0] - m).exp() / z
    } else {
        0.0
    }
}

/// Where a greedy episode would best have stopped: the visited node with the
/// highest stop probability so far, and the object predicted there.
#[derive(Clone, Debug)]
struct StopPick {
    prob: f32,
    node: usize,
    obj: Option<String>,
}

fn pick_stop(best: &mut Option<StopPick>, prob: f32, node: usize, obj: Option<String>) {
    if best.as_ref().is_none_or(|b| prob > b.prob) {
        *best = Some(StopPick { prob, node, obj });
    }
}

/// Index of the best object token of row `r` (tokens `NUM_VIEWS..`), if any.
fn best_object(scores: &[f32], v: usize, r: usize, n: usize) -> Option<usize> {
    let row = &scores[r * v + NUM_VIEWS..r * v + NUM_VIEWS + n];
    (0..n).max_by(|&i, &j| row[i].total_cmp(&row[j]))
}

/// Greedy decoding of one batch of episodes, one environment step at a
/// time: what [`rollout`] runs for [`Feedback::Greedy`]. Per step, call
/// [`Greedy::act`] once and step the environment with its actions; then
/// [`Greedy::finish`] applies DUET's end rule. The environment's episodes
/// must be those whose instructions [`Greedy::begin`] encoded, in order.
pub struct Greedy {
    state: EpisodeState,
    memory: Vec<EpisodeMemory>,
    max_step_id: usize,
    max_actions: usize,
    /// Steps scored so far.
    steps: usize,
    /// Per row: (viewpoint, best object there) of the last observed step.
    seen_obj: Vec<Option<(usize, Option<String>)>>,
    /// The viewpoint of each row's last scored step, and its best stop.
    scored_vp: Vec<Option<usize>>,
    best_stop: Vec<Option<StopPick>>,
}

impl Greedy {
    /// Encodes the batch's instructions (`[CLS] .. [SEP]` ids, one row per
    /// episode) once; episodes get at most `max_actions` scored steps.
    pub fn begin(
        model: &NavModel,
        data: &NavData,
        tokens: &[&[u32]],
        max_actions: usize,
        device: &Device,
    ) -> Result<Self, CosmoError> {
        let b = tokens.len();
        Ok(Greedy {
            state: model.begin_episode(&text_batch(tokens, data.specials.pad), device)?,
            memory: vec![EpisodeMemory::default(); b],
            max_step_id: model.step_embedding.weight.dims()[0] - 1,
            max_actions,
            steps: 0,
            seen_obj: vec![None; b],
            scored_vp: vec![None; b],
            best_stop: vec![None; b],
        })
    }

    /// Steps scored so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The inputs of the next scored step (1-based `steps + 1`).
    fn inputs(
        &mut self,
        model: &NavModel,
        data: &NavData,
        obs: &[Observation<'_>],
    ) -> Result<(StepInputs, Vec<Option<Arc<VpObjects>>>), CosmoError> {
        let step = self.steps + 1;
        step_inputs(
            data,
            model.pano_order,
            obs,
            &mut self.memory,
            step,
            self.max_step_id,
        )
    }

    /// Scores the current step of every episode of `env` and returns each
    /// running episode's argmax action (Stop for finished ones, and for all
    /// once every episode is done or `max_actions` steps were scored).
    pub fn act(
        &mut self,
        model: &NavModel,
        data: &NavData,
        env: &NavEnv,
    ) -> Result<Vec<Action>, CosmoError> {
        let b = env.len();
        if env.all_done() || self.steps >= self.max_actions {
            return Ok(vec![Action::Stop; b]);
        }
        let active: Vec<bool> = env.episodes().iter().map(|e| !e.done()).collect();
        let nodes: Vec<usize> = env.episodes().iter().map(|e| e.map().current()).collect();
        let obs = env.observe();
        let vps: Vec<usize> = obs.iter().map(|o| o.vp).collect();
        let (StepInputs { pano, map }, objects) = self.inputs(model, data, &obs)?;
        let out = model.step(&mut self.state, &pano, &map)?;
        self.steps += 1;
        let g = map.tokens;
        let scores = host(&out.fused);
        let valid = host_mask(&out.fused_mask);
        if let Some(obj_scores) = &out.objects {
            let os = host(obj_scores);
            for r in (0..b).filter(|&r| active[r]) {
                if let Some(objs) = &objects[r] {
                    let best = best_object(&os, pano.tokens, r, objs.len());
                    self.seen_obj[r] = Some((vps[r], best.map(|j| objs.obj_ids[j].clone())));
                }
            }
        }
        let mut actions = vec![Action::Stop; b];
        for r in (0..b).filter(|&r| active[r]) {
            let row = &scores[r * g..(r + 1) * g];
            let ok = &valid[r * g..(r + 1) * g];
            let argmax = (0..g)
                .filter(|&k| ok[k])
                .max_by(|&i, &j| row[i].total_cmp(&row[j]))
                .unwrap_or(0);
            let obj = self.seen_obj[r]
                .as_ref()
                .filter(|(vp, _)| *vp == vps[r])
                .and_then(|(_, o)| o.clone());
            pick_stop(&mut self.best_stop[r], stop_prob(row, ok), nodes[r], obj);
            self.scored_vp[r] = Some(vps[r]);
            actions[r] = action_of(argmax);
        }
        Ok(actions)
    }

    /// DUET's end of a greedy batch: stops the episodes still running, and
    /// ends every episode at the visited node where its stop probability was
    /// highest (walking back there if need be, see [`NavEnv::end_at`]).
    /// Returns each episode's object predicted there.
    pub fn finish(
        mut self,
        model: &NavModel,
        data: &NavData,
        env: &mut NavEnv,
    ) -> Result<Vec<Option<String>>, CosmoError> {
        let b = env.len();
        // Episodes that ended by moving (out of actions, map exhausted) stand
        // on a viewpoint never scored: one more observation scores its stop
        // probability and grounds the object there.
        let last_vp = |e: &vln::env::Episode| e.trajectory().last().expect("non-empty").0;
        let unscored: Vec<bool> = env
            .episodes()
            .iter()
            .zip(&self.scored_vp)
            .map(|(e, s)| s.is_some_and(|vp| vp != last_vp(e)))
            .collect();
        if unscored.contains(&true) {
            let obs = env.observe();
            let (StepInputs { pano, map }, objects) = self.inputs(model, data, &obs)?;
            let out = model.step(&mut self.state, &pano, &map)?;
            let g = map.tokens;
            let scores = host(&out.fused);
            let valid = host_mask(&out.fused_mask);
            let os = out.objects.as_ref().map(host);
            for (r, o) in obs.iter().enumerate() {
                if !unscored[r] {
                    continue;
                }
                let obj = match (&os, &objects[r]) {
                    (Some(os), Some(objs)) => {
                        best_object(os, pano.tokens, r, objs.len()).map(|j| objs.obj_ids[j].clone())
                    }
                    _ => None,
                };
                let p = stop_prob(&scores[r * g..(r + 1) * g], &valid[r * g..(r + 1) * g]);
                pick_stop(&mut self.best_stop[r], p, o.map.current(), obj);
            }
        }
        // Episodes still running at the action budget stop first.
        env.step(&vec![Action::Stop; b]).map_err(vln_err)?;
        for (r, pick) in self.best_stop.iter().enumerate() {
            if let Some(p) = pick {
                if p.node != env.episode(r).map().current() {
                    env.end_at(r, p.node).map_err(vln_err)?;
                }
            }
        }
        Ok(self
            .best_stop
            .into_iter()
            .map(|p| p.and_then(|p| p.obj))
            .collect())
    }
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
    if feedback == Feedback::Greedy {
        let mut greedy = Greedy::begin(model, data, &tokens, max_actions, device)?;
        while !env.all_done() && greedy.steps() < max_actions {
            let actions = greedy.act(model, data, &env)?;
            env.step(&actions).map_err(vln_err)?;
        }
        let pred_objs = greedy.finish(model, data, &mut env)?;
        return Ok(Rollout {
            loss: None,
            env,
            decisions: 0,
            agree: 0,
            entropy: 0.0,
            off_expert: 0,
            og_loss: None,
            og_targets: 0,
            og_correct: 0,
            pred_objs,
        });
    }
    let mut state = model.begin_episode(&text_batch(&tokens, data.specials.pad), device)?;
    let mut memory = vec![EpisodeMemory::default(); b];
    let max_step_id = model.step_embedding.weight.dims()[0] - 1;
    let mut loss: Option<Tensor<1>> = None;
    let (mut decisions, mut agree) = (0, 0);
    let (mut entropy, mut off_expert) = (0.0, 0);
    let mut og_loss: Option<Tensor<1>> = None;
    let (mut og_targets, mut og_correct) = (0, 0);
    // Per row: (viewpoint, best object there) of the last observed step.
    let mut seen_obj: Vec<Option<(usize, Option<String>)>> = vec![None; b];
    // Teacher forcing: the detours still to walk (see `NavItem::detour`).
    let mut detours: Vec<Option<usize>> = match feedback {
        Feedback::Teacher => items.iter().map(|it| it.detour).collect(),
        _ => vec![None; b],
    };
    for t in 0..max_actions {
        if env.all_done() {
            break;
        }
        let active: Vec<bool> = env.episodes().iter().map(|e| !e.done()).collect();
        let (pano, map, objects, vps) = {
            let obs = env.observe();
            let vps: Vec<usize> = obs.iter().map(|o| o.vp).collect();
            let (inputs, o) = step_inputs(
                data,
                model.pano_order,
                &obs,
                &mut memory,
                t + 1,
                max_step_id,
            )?;
            (inputs.pano, inputs.map, o, vps)
        };
        let out = model.step(&mut state, &pano, &map)?;
        let g = map.tokens;
        let scores = host(&out.fused);
        let valid = host_mask(&out.fused_mask);
        let experts = env.expert_actions();
        let walks = detour_actions(&env, &mut detours, max_actions / 2);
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
                Feedback::Teacher => token_of(walks[r].unwrap_or(experts[r])),
                Feedback::Greedy => unreachable!("greedy rollouts run in `Greedy`"),
                Feedback::Sample => {
                    // NaN-propagating max: a NaN score makes every weight
                    // NaN, so nothing is drawn and the step takes the argmax;
                    // its loss is NaN too and the trainer's NaN policy acts.
                    let m = valid_max(row, ok);
                    let w: Vec<f64> = (0..g)
                        .map(|k| {
                            if ok[k] {
                                ((row[k] - m) as f64).exp()
                            } else {
                                0.0
                            }
                        })
                        .collect();
                    rng.weighted(&w).unwrap_or(argmax)
                }
            };
            if active[r] {
                decisions += 1;
                agree += (argmax == token_of(experts[r])) as usize;
                off_expert += (chosen != token_of(experts[r])) as usize;
                entropy += softmax_entropy(row, ok);
            }
            actions.push(action_of(chosen));
        }
        let n_active = active.iter().filter(|a| **a).count();
        if n_active > 0 {
            let targets: Vec<i64> = experts.iter().map(|a| token_of(*a) as i64).collect();
            let weights: Vec<f32> = active
                .iter()
                .map(|a| if *a { 1.0 / n_active as f32 } else { 0.0 })
                .collect();
            let tgt =
                Tensor::<1, Int>::from_data(TensorData::new(targets, [b]), device).reshape([b, 1]);
            let w = Tensor::<1>::from_data(TensorData::new(weights, [b]), device);
            let nll = log_softmax(out.fused, 1).gather(1, tgt).reshape([b]).neg();
            let step_loss = (nll * w).sum();
            loss = Some(match loss {
                None => step_loss,
                Some(l) => l + step_loss,
            });
        }
        env.step(&actions).map_err(vln_err)?;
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
        entropy,
        off_expert,
        og_loss,
        og_targets,
        og_correct,
        pred_objs,
    })
}

/// The largest valid score, NaN if any valid one is NaN (so that a NaN is
/// never dropped), -inf when none is valid.
fn valid_max(scores: &[f32], valid: &[bool]) -> f32 {
    scores
        .iter()
        .zip(valid)
        .filter(|(_, v)| **v)
        .fold(f32::NEG_INFINITY, |a, (s, _)| {
            if a.is_nan() || s.is_nan() {
                f32::NAN
            } else {
                a.max(*s)
            }
        })
}

/// The entropy (nats) of the softmax over the valid entries of `scores`;
/// NaN when a valid score is NaN, 0 when none is valid.
fn softmax_entropy(scores: &[f32], valid: &[bool]) -> f64 {
    let m = valid_max(scores, valid) as f64;
    if m == f64::NEG_INFINITY {
        return 0.0;
    }
    let shifted = || {
        scores
            .iter()
            .zip(valid)
            .filter(|(_, v)| **v)
            .map(move |(s, _)| *s as f64 - m)
    };
    // H = log Z - E_p[s - m], with p = exp(s - m) / Z.
    let z: f64 = shifted().map(f64::exp).sum();
    z.ln() - shifted().map(|d| d.exp() * d).sum::<f64>() / z
}

/// Each row's move toward its detour, clearing the detours reached, those
/// that met a goal on the way (the expert stops there: a goal walked past
/// is a visited node, which no action can return to), those that no move
/// brings closer and those still unreached after `budget` actions (so that
/// actions remain to walk back), after which the row follows the expert.
fn detour_actions(
    env: &NavEnv,
    detours: &mut [Option<usize>],
    budget: usize,
) -> Vec<Option<Action>> {
    detours
        .iter_mut()
        .zip(env.episodes())
        .map(|(detour, e)| {
            let v = (*detour)?;
            let here = e.map().current_viewpoint();
            let over =
                here == v || e.goals().contains(&here) || e.actions_taken() >= budget || e.done();
            // The expert toward v alone: Stop only when no move is left.
            let walk = (!over)
                .then(|| expert_action(e.graph(), e.map(), &[v]))
                .filter(|a| *a != Action::Stop);
            if walk.is_none() {
                *detour = None;
            }
            walk
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_probability_is_the_softmax_over_valid_tokens() {
        // Valid logits [ln 2, ln 1, ln 5] (token 2 masked): P(stop) = 2 / 8.
        let row = [2f32.ln(), 0.0, 100.0, 5f32.ln()];
        let ok = [true, true, false, true];
        assert!((stop_prob(&row, &ok) - 0.25).abs() < 1e-6);
        assert_eq!(stop_prob(&row, &[false, true, true, true]), 0.0);
    }

    #[test]
    fn policy_entropy_is_over_valid_tokens_and_keeps_nan() {
        // Valid probabilities 2/8, 1/8, 5/8 (token 2 masked).
        let row = [2f32.ln(), 0.0, 100.0, 5f32.ln()];
        let ok = [true, true, false, true];
        let want: f64 = [0.25f64, 0.125, 0.625].iter().map(|p| -p * p.ln()).sum();
        assert!((softmax_entropy(&row, &ok) - want).abs() < 1e-6);
        let uniform = softmax_entropy(&[7.0, 7.0, 7.0], &[true; 3]);
        assert!((uniform - 3f64.ln()).abs() < 1e-12);
        assert_eq!(softmax_entropy(&[3.0, -1.0], &[true, false]), 0.0);
        assert_eq!(softmax_entropy(&[3.0], &[false]), 0.0);
        assert!(softmax_entropy(&[f32::NAN, 1.0], &[true, true]).is_nan());
        assert!(softmax_entropy(&[1.0, f32::NAN], &[true, true]).is_nan());
        assert!(stop_prob(&[1.0, f32::NAN], &[true, true]).is_nan());
    }

    #[test]
    fn the_first_highest_stop_probability_is_kept() {
        let mut best = None;
        for (p, node) in [(0.2, 0), (0.7, 3), (0.7, 4), (0.5, 5)] {
            pick_stop(&mut best, p, node, Some(format!("obj{node}")));
        }
        let b = best.unwrap();
        assert_eq!((b.prob, b.node, b.obj.as_deref()), (0.7, 3, Some("obj3")));
    }
}
