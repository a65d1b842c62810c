//! Colours and sizes shared by the maps and the report, chosen to stay
//! apart for colour-blind readers (orange vs blue) and on grey paper.

pub const TRUTH: &str = "#f28e2b";
pub const PREDICTED: &str = "#1f4fbf";
pub const GOAL_FILL: &str = "#ffd21f";
pub const GOAL_STROKE: &str = "#6b5200";
pub const START: &str = "#111111";
pub const EDGE: &str = "#c4c4c4";
pub const NODE: &str = "#9a9a9a";
pub const PANEL_BG: &str = "#f6f6f3";
pub const PANEL_BORDER: &str = "#d8d8d2";
pub const TEXT: &str = "#222222";
pub const MUTED: &str = "#666666";
pub const SUCCESS: &str = "#2e7d32";
pub const FAILURE: &str = "#c62828";

/// Picture width (px); the height follows from the house and the text.
pub const WIDTH: f64 = 1200.0;
pub const MARGIN: f64 = 24.0;
pub const PANEL_GAP: f64 = 16.0;
/// Ground truth is drawn wide and translucent under the agent's thin line,
/// so both stay visible where they coincide.
pub const TRUTH_WIDTH: f64 = 11.0;
pub const TRUTH_OPACITY: f64 = 0.55;
pub const PREDICTED_WIDTH: f64 = 3.0;
