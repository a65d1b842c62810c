//! Pictures of what an agent did: top-down trajectory maps and HTML reports.
//!
//! The renderer works on plain data ([`EpisodeScene`]); [`episode`] builds that
//! from the navigation core's graph, annotations and predictions.
//!
//! Where to start: [`render_svg`] (or [`save_map`] for PNG / SVG files) draws
//! one episode; [`write_report`] writes a run's HTML report; [`Sources`]
//! finds the files an episode is drawn from.
//!
//! A three-node episode drawn in memory:
//!
//! ```
//! use vln_viz::{render_svg, EpisodeScene, MapNode};
//!
//! let node = |id: &str, x: f64, y: f64| MapNode { id: id.into(), x, y, floor_z: 0.0 };
//! let scene = EpisodeScene {
//!     title: "toy episode".into(),
//!     nodes: vec![node("a", 0.0, 0.0), node("b", 3.0, 0.0), node("c", 3.0, 4.0)],
//!     edges: vec![(0, 1), (1, 2)],
//!     truth: vec![0, 1, 2],
//!     predicted: vec![0, 1],
//!     instruction: "Walk east, then turn left.".into(),
//!     ..Default::default()
//! };
//! let svg = render_svg(&scene)?;
//! assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
//! assert!(svg.contains("toy episode") && svg.contains("Walk east"));
//! // A node index past the graph is an error, not a panic.
//! let broken = EpisodeScene { truth: vec![0, 7], ..scene };
//! assert!(render_svg(&broken).is_err());
//! # Ok::<(), vln_viz::Error>(())
//! ```

pub mod buckets;
pub mod curves;
pub mod episode;
pub mod error;
pub mod floors;
pub mod map;
pub mod output;
pub mod projection;
pub mod raster;
pub mod report;
pub mod scene;
pub mod source;
pub mod style;
pub mod svg;
pub mod text;

pub use episode::{build_episode, BuiltEpisode, Episode, Target};
pub use error::{Error, Result};
pub use map::{layout, render_svg, MapLayout, Panel};
pub use output::{encode_map, save_map, write_atomic, Format};
pub use projection::{Projection, Rect};
pub use report::{write_report, ReportOptions, ReportSummary, Run};
pub use scene::{EpisodeScene, MapNode};
pub use source::{find_prediction, Sources};
