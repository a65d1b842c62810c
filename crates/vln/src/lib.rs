//! ML-free core of cosmo: everything between files on disk and the network's
//! inputs, and between the network's actions and the standard metrics.
//!
//! Data flows one way: files -> graphs/annotations/features -> environment
//! -> batches -> (network, elsewhere) -> actions -> trajectories -> metrics.
//!
//! Where to start: [`graph::Connectivity`] loads a scan's navigation graph
//! ([`graph::ScanGraph`]: shortest paths, panorama candidates);
//! [`env::NavEnv`] runs episodes on it and [`expert`] steers them;
//! [`batch`] turns observations into the network's inputs;
//! [`metrics::score`] scores predictions with the R2R / REVERIE metrics;
//! [`synth`] generates a whole synthetic dataset.
//!
//! A graph built in memory (three viewpoints on an L, 3 m east then 4 m
//! north), its distances and the panorama views its neighbours fall in:
//!
//! ```
//! use vln::graph::{NodeSpec, ScanGraph};
//!
//! let node = |id: &str, x: f64, y: f64| NodeSpec {
//!     id: id.into(),
//!     position: [x, y, 1.5],
//!     height: 1.5,
//! };
//! let nodes = vec![node("a", 0.0, 0.0), node("b", 3.0, 0.0), node("c", 3.0, 4.0)];
//! let g = ScanGraph::build("toy", nodes, &[(0, 1), (1, 2)])?;
//!
//! assert_eq!(g.distance(0, 2), 7.0); // along the edges: 3 + 4
//! assert_eq!(g.euclidean(0, 2), 5.0); // straight across: 3-4-5
//! assert_eq!(g.path(0, 2), Some(vec![0, 1, 2]));
//! // Headings turn from +y (north) toward +x: "b" lies a quarter turn right of "a".
//! let (heading, elevation) = g.direction(0, 1);
//! assert!((heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12 && elevation == 0.0);
//! // From "b", "a" (270 deg) and "c" (0 deg) fall in the middle row's
//! // views 12 + 9 and 12 + 0 of the 36.
//! let views: Vec<usize> = g.candidates(1).iter().map(|c| c.view_index).collect();
//! assert_eq!(views, [21, 12]);
//! # Ok::<(), vln::Error>(())
//! ```

pub mod annotations;
pub mod atomic;
pub mod baselines;
pub mod batch;
pub mod check;
pub mod env;
pub mod error;
pub mod expert;
pub mod features;
pub mod geometry;
pub mod graph;
pub mod mattersim;
pub mod metrics;
pub mod preds;
pub mod synth;
pub mod tokenizer;
pub mod topo;

pub use error::{Error, Result};
