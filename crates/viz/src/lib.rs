//! Pictures of what an agent did: top-down trajectory maps and HTML reports.
//!
//! The renderer works on plain data (`EpisodeScene`); `episode` builds that
//! from the navigation core's graph, annotations and predictions.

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
