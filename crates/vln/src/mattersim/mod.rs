//! A rendering-free Matterport3D simulator with upstream's Python-facing
//! behaviour (peteanderson80/Matterport3DSimulator, master and v0.1; the
//! contract is ../shared/MATTERSIM.md): the same defaults, the same
//! "read at initialize" setters, the same pose discretisation, navigable
//! locations equal to upstream's bit for bit, and upstream's error types
//! and texts. The Python package wraps it as `import MatterSim`.
//!
//! ```
//! use vln::mattersim::Simulator;
//! let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/connectivity");
//! let mut sim = Simulator::new();
//! sim.set_nav_graph_path(dir);
//! sim.set_rendering_enabled(false);
//! sim.set_discretized_viewing_angles(true);
//! sim.initialize()?;
//! let vp = "c9e8dc09263e4d0da77d16de0ecddd39";
//! sim.new_episode(&["8194nk5LbLH"], &[vp], &[0.0], &[0.0])?;
//! let state = &sim.states()[0];
//! assert_eq!(state.view_index, 12); // heading 0, level: the middle row
//! assert_eq!(state.navigable[0].viewpoint_id, vp); // index 0 is where the agent is
//! sim.make_action(&[0], &[1.0], &[0.0])?; // turn right one step
//! assert_eq!(sim.states()[0].view_index, 13);
//! # Ok::<(), vln::mattersim::SimError>(())
//! ```

mod error;
mod navigable;
mod scans;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

pub use error::{SimError, SimErrorKind, SimResult};
pub use navigable::{
    navigable_locations, set_pose, Camera, Pose, ViewPoint, ELEVATION_INCREMENT, HEADING_COUNT,
};
pub use scans::{load as load_scan, SimScan};

/// The settings, with upstream's defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub width: u32,
    pub height: u32,
    /// Vertical field of view (radians); never validated, as upstream (some
    /// precompute scripts pass degrees).
    pub vfov: f64,
    pub min_elevation: f64,
    pub max_elevation: f64,
    pub nav_graph_path: PathBuf,
    pub dataset_path: PathBuf,
    pub rendering: bool,
    pub discretized: bool,
    pub restricted: bool,
    pub preloading: bool,
    pub depth: bool,
    pub batch_size: usize,
    pub cache_size: u32,
    pub seed: i64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            width: 320,
            height: 240,
            vfov: 0.8,
            min_elevation: -0.94,
            max_elevation: 0.94,
            nav_graph_path: PathBuf::from("./connectivity"),
            dataset_path: PathBuf::from("./data/v1/scans"),
            rendering: true,
            discretized: false,
            restricted: true,
            preloading: false,
            depth: false,
            batch_size: 1,
            cache_size: 200,
            seed: 1,
        }
    }
}

/// One agent's state, as upstream's `SimState` (minus the images).
#[derive(Debug, Clone, PartialEq)]
pub struct AgentState {
    pub scan_id: String,
    pub step: u32,
    pub location: ViewPoint,
    pub heading: f64,
    pub elevation: f64,
    pub view_index: u32,
    /// `navigable[0]` is the current location.
    pub navigable: Vec<ViewPoint>,
}

impl AgentState {
    fn empty() -> Self {
        AgentState {
            scan_id: String::new(),
            step: 0,
            location: ViewPoint {
                viewpoint_id: String::new(),
                ix: 0,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                rel_heading: 0.0,
                rel_elevation: 0.0,
                rel_distance: 0.0,
            },
            heading: 0.0,
            elevation: 0.0,
            view_index: 0,
            navigable: Vec::new(),
        }
    }
}

/// Upstream's accumulated timers (`timingInfo`, `resetTimers`).
#[derive(Debug, Clone, Default)]
struct Timers {
    process: Duration,
    wall_start: Option<Instant>,
}

/// The simulator: a batch of agents moving on navigation graphs.
#[derive(Debug)]
pub struct Simulator {
    config: SimConfig,
    initialized: bool,
    states: Vec<AgentState>,
    /// One graph per agent, once it has had an episode.
    graphs: Vec<Option<Arc<SimScan>>>,
    rng: StdRng,
    timers: Timers,
}

impl Default for Simulator {
    fn default() -> Self {
        Self::new()
    }
}

impl Simulator {
    pub fn new() -> Self {
        Simulator {
            config: SimConfig::default(),
            initialized: false,
            states: Vec::new(),
            graphs: Vec::new(),
            rng: StdRng::seed_from_u64(1),
            timers: Timers::default(),
        }
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    // Camera settings apply at every later call, as upstream.
    pub fn set_camera_resolution(&mut self, width: u32, height: u32) {
        self.config.width = width;
        self.config.height = height;
    }
    pub fn set_camera_vfov(&mut self, vfov: f64) {
        self.config.vfov = vfov;
    }
    /// Applies only when `-pi/2 < min < 0 < max < pi/2`; says whether it did.
    pub fn set_elevation_limits(&mut self, min: f64, max: f64) -> bool {
        let ok = min < 0.0
            && min > -std::f64::consts::FRAC_PI_2
            && max > 0.0
            && max < std::f64::consts::FRAC_PI_2;
        if ok {
            self.config.min_elevation = min;
            self.config.max_elevation = max;
        }
        ok
    }

    /// Runs `f` on the config unless initialized: upstream reads these
    /// settings at `initialize()` only and ignores later calls.
    fn before_init(&mut self, f: impl FnOnce(&mut SimConfig)) {
        if !self.initialized {
            f(&mut self.config);
        }
    }
    pub fn set_nav_graph_path(&mut self, path: impl AsRef<Path>) {
        let p = path.as_ref().to_path_buf();
        self.before_init(|c| c.nav_graph_path = p);
    }
    pub fn set_dataset_path(&mut self, path: impl AsRef<Path>) {
        let p = path.as_ref().to_path_buf();
        self.before_init(|c| c.dataset_path = p);
    }
    pub fn set_rendering_enabled(&mut self, v: bool) {
        self.before_init(|c| c.rendering = v);
    }
    pub fn set_discretized_viewing_angles(&mut self, v: bool) {
        self.before_init(|c| c.discretized = v);
    }
    pub fn set_restricted_navigation(&mut self, v: bool) {
        self.before_init(|c| c.restricted = v);
    }
    pub fn set_preloading_enabled(&mut self, v: bool) {
        self.before_init(|c| c.preloading = v);
    }
    pub fn set_depth_enabled(&mut self, v: bool) {
        self.before_init(|c| c.depth = v);
    }
    pub fn set_batch_size(&mut self, n: usize) {
        self.before_init(|c| c.batch_size = n);
    }
    pub fn set_cache_size(&mut self, n: u32) {
        self.before_init(|c| c.cache_size = n);
    }
    pub fn set_seed(&mut self, seed: i64) {
        self.before_init(|c| c.seed = seed);
    }

    /// Checks the settings and allocates the agents. Rendering cannot be
    /// offered (there is no renderer), so it is refused with the fix; the
    /// graph folder must exist (scans are read lazily, scans.txt is not
    /// needed).
    pub fn initialize(&mut self) -> SimResult<()> {
        if self.config.rendering {
            return Err(SimError::runtime(
                "MatterSim: rendering is not available in this rendering-free drop-in \
                 (cosmo-vln); call setRenderingEnabled(False) before initialize() and read \
                 precomputed image features instead",
            ));
        }
        if self.config.batch_size == 0 {
            return Err(SimError::value(
                "MatterSim: batch size must be at least 1 (setBatchSize)",
            ));
        }
        if !self.config.nav_graph_path.is_dir() {
            return Err(SimError::value(format!(
                "MatterSim: Could not open list of scans at: {}, is path valid?",
                self.config.nav_graph_path.join("scans.txt").display()
            )));
        }
        let n = self.config.batch_size;
        self.states = vec![AgentState::empty(); n];
        self.graphs = vec![None; n];
        self.rng = StdRng::seed_from_u64(self.config.seed as u64);
        self.initialized = true;
        Ok(())
    }

    /// Ends the simulator: later actions need a new `initialize()`.
    pub fn close(&mut self) {
        self.initialized = false;
    }

    fn camera(&self) -> Camera {
        Camera {
            width: self.config.width,
            height: self.config.height,
            vfov: self.config.vfov,
            restricted: self.config.restricted,
        }
    }

    fn limits(&self) -> (f64, f64) {
        (self.config.min_elevation, self.config.max_elevation)
    }

    /// Lists shorter than the batch are upstream's IndexError; longer ones
    /// are accepted and their tail ignored.
    fn check_len(&self, call: &str, what: &str, len: usize) -> SimResult<()> {
        let n = self.config.batch_size;
        if len < n {
            return Err(SimError::index(format!(
                "MatterSim: {call}: {what} has {len} entries, expected one per agent (batch size {n})"
            )));
        }
        Ok(())
    }

    /// Starts an episode for every agent: scan, viewpoint (empty = a random
    /// included one), heading and elevation; step 0. Initializes first if
    /// needed. Either every agent starts or, on an error, none changes.
    pub fn new_episode(
        &mut self,
        scan_ids: &[&str],
        viewpoint_ids: &[&str],
        headings: &[f64],
        elevations: &[f64],
    ) -> SimResult<()> {
        let t = Instant::now();
        if !self.initialized {
            self.initialize()?;
        }
        self.check_len("newEpisode", "scanIds", scan_ids.len())?;
        self.check_len("newEpisode", "viewpointIds", viewpoint_ids.len())?;
        self.check_len("newEpisode", "headings", headings.len())?;
        self.check_len("newEpisode", "elevations", elevations.len())?;
        let mut starts = Vec::with_capacity(self.config.batch_size);
        for k in 0..self.config.batch_size {
            let scan = scans::load(&self.config.nav_graph_path, scan_ids[k])?;
            let ix = if viewpoint_ids[k].is_empty() {
                self.random_viewpoint(&scan)?
            } else {
                scan.index(viewpoint_ids[k])?
            };
            starts.push((scan, ix, headings[k], elevations[k]));
        }
        for (k, (scan, ix, h, e)) in starts.into_iter().enumerate() {
            self.start(k, scan, ix, h, e);
        }
        self.timers.wall_start.get_or_insert(t);
        self.timers.process += t.elapsed();
        Ok(())
    }

    /// Upstream's `newRandomEpisode`: per agent a random included viewpoint
    /// of its scan (drawn from the `setSeed` stream), a random heading in
    /// [0, 2 pi), elevation 0.
    pub fn new_random_episode(&mut self, scan_ids: &[&str]) -> SimResult<()> {
        let t = Instant::now();
        if !self.initialized {
            self.initialize()?;
        }
        self.check_len("newRandomEpisode", "scanIds", scan_ids.len())?;
        let mut starts = Vec::with_capacity(self.config.batch_size);
        for &scan_id in &scan_ids[..self.config.batch_size] {
            let scan = scans::load(&self.config.nav_graph_path, scan_id)?;
            let ix = self.random_viewpoint(&scan)?;
            let heading = self.rng.random_range(0.0..2.0 * std::f64::consts::PI);
            starts.push((scan, ix, heading));
        }
        for (k, (scan, ix, h)) in starts.into_iter().enumerate() {
            self.start(k, scan, ix, h, 0.0);
        }
        self.timers.wall_start.get_or_insert(t);
        self.timers.process += t.elapsed();
        Ok(())
    }

    /// A uniform raw index, then forward (wrapping) to the first included
    /// viewpoint: upstream's rule for random starts.
    fn random_viewpoint(&mut self, scan: &SimScan) -> SimResult<u32> {
        let n = scan.len();
        if n > 0 {
            let start = self.rng.random_range(0..n);
            if let Some(i) = (0..n).map(|d| (start + d) % n).find(|&i| scan.included[i]) {
                return Ok(i as u32);
            }
        }
        Err(SimError::value(format!(
            "MatterSim: ScanId: {} has no included viewpoints!",
            scan.scan
        )))
    }

    fn start(&mut self, k: usize, scan: Arc<SimScan>, ix: u32, heading: f64, elevation: f64) {
        let pose = set_pose(
            heading,
            elevation,
            self.config.discretized,
            self.limits(),
            self.states[k].view_index,
        );
        let location = ViewPoint::here(&scan, ix);
        let navigable = navigable_locations(
            &scan,
            &location,
            pose.heading,
            pose.elevation,
            self.camera(),
        );
        self.states[k] = AgentState {
            scan_id: scan.scan.clone(),
            step: 0,
            location,
            heading: pose.heading,
            elevation: pose.elevation,
            view_index: pose.view_index,
            navigable,
        };
        self.graphs[k] = Some(scan);
    }

    /// Per agent: move to `navigable[index]` (0 stays), then turn by
    /// `heading` and tilt by `elevation` (in discretized mode one step in
    /// the sign's direction), step + 1, and recompute what is navigable.
    /// Every index is checked before any agent moves.
    pub fn make_action(
        &mut self,
        indices: &[i64],
        headings: &[f64],
        elevations: &[f64],
    ) -> SimResult<()> {
        let t = Instant::now();
        if !self.initialized {
            return Err(SimError::runtime(
                "MatterSim: newEpisode must be called before makeAction",
            ));
        }
        self.check_len("makeAction", "index", indices.len())?;
        self.check_len("makeAction", "heading", headings.len())?;
        self.check_len("makeAction", "elevation", elevations.len())?;
        let n = self.config.batch_size;
        for (k, &i) in indices[..n].iter().enumerate() {
            if i < 0 || i as usize >= self.states[k].navigable.len() {
                return Err(SimError::value(format!(
                    "MatterSim: Invalid action index: {i} in environment {k} of {n}"
                )));
            }
        }
        let camera = self.camera();
        let limits = self.limits();
        for k in 0..n {
            let Some(scan) = self.graphs[k].clone() else {
                continue; // unreachable: an empty navigable list refused every index
            };
            let s = &mut self.states[k];
            let mut location = s.navigable[indices[k] as usize].clone();
            location.rel_heading = 0.0;
            location.rel_elevation = 0.0;
            location.rel_distance = 0.0;
            s.location = location;
            s.step += 1;
            let (mut dh, mut de) = (headings[k], elevations[k]);
            if self.config.discretized {
                dh = step_by_sign(dh, 2.0 * std::f64::consts::PI / HEADING_COUNT as f64);
                de = step_by_sign(de, ELEVATION_INCREMENT);
            }
            let pose = set_pose(
                s.heading + dh,
                s.elevation + de,
                self.config.discretized,
                limits,
                s.view_index,
            );
            s.heading = pose.heading;
            s.elevation = pose.elevation;
            s.view_index = pose.view_index;
            s.navigable = navigable_locations(&scan, &s.location, s.heading, s.elevation, camera);
        }
        self.timers.process += t.elapsed();
        Ok(())
    }

    /// The agents' states (empty before `initialize()`).
    pub fn states(&self) -> &[AgentState] {
        &self.states
    }

    pub fn reset_timers(&mut self) {
        self.timers = Timers::default();
    }

    /// Upstream's timing report; no frames are ever rendered here.
    pub fn timing_info(&self) -> String {
        let wall = self
            .timers
            .wall_start
            .map_or(0.0, |t| t.elapsed().as_secs_f64() * 1e3);
        let process = self.timers.process.as_secs_f64() * 1e3;
        format!(
            "Preloading images: 0 minutes\nRendered 0 frames\nWall time: {wall} ms, (0 fps)\n\
             Process time: {process} ms, (0 fps)\n\tTexture loading: 0 ms\n\tRendering: 0 ms\n\
             \tReading rendered image: 0 ms\n"
        )
    }
}

/// Upstream's discretized increments: +step for positive input, -step for
/// negative, zero (and NaN) unchanged.
fn step_by_sign(v: f64, step: f64) -> f64 {
    if v > 0.0 {
        step
    } else if v < 0.0 {
        -step
    } else {
        v
    }
}
