//! A run's data -> [`vln::batch`]: fetches each row's view and object
//! features from [`NavData`] and calls the one builder,
//! [`vln::batch::step_inputs`].

use std::sync::Arc;

use vln::batch::{EpisodeMemory, PanoOrder, PanoRow, StepInputs, VpObjects};
use vln::env::Observation;

use crate::error::CosmoError;

use super::data::NavData;

/// [`vln::batch::step_inputs`] for the observations `obs` of `data`'s
/// scans, plus each row's objects (token `NUM_VIEWS + j` is object j of its
/// row; `None` for data without objects).
pub fn step_inputs(
    data: &NavData,
    order: PanoOrder,
    obs: &[Observation<'_>],
    memory: &mut [EpisodeMemory],
    step: usize,
    max_step_id: usize,
) -> Result<(StepInputs, Vec<Option<Arc<VpObjects>>>), CosmoError> {
    let views = obs
        .iter()
        .map(|o| data.view_features(o.graph.scan(), o.vp))
        .collect::<Result<Vec<_>, _>>()?;
    let objects = obs
        .iter()
        .map(|o| data.objects(o.graph.scan(), o.vp))
        .collect::<Result<Vec<_>, _>>()?;
    let rows: Vec<PanoRow<'_>> = views
        .iter()
        .zip(&objects)
        .map(|(v, o)| PanoRow {
            views: v,
            objects: o.as_deref(),
        })
        .collect();
    let inputs =
        vln::batch::step_inputs(order, obs, &rows, data.feat_dim, memory, step, max_step_id)?;
    Ok((inputs, objects))
}
