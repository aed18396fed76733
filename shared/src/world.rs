//! The one world loop: a robot moves, every sensor of a [`Team`] chooses a
//! view and observes, the forward filter fuses what reached it, and the
//! [`Objective`] scores the episode.
//!
//! Evaluation of policies, evaluation of distilled controllers, the
//! hardware-in-the-loop simulator and the golden test vectors all run
//! episodes through [`World::run`]; they differ only in their [`Team`]. The
//! batched trainer replays the same draws through [`stream`] and
//! [`sample_robot`] (one batch of episodes in lockstep, see
//! `planner::training::train`), and a test holds it to this loop.
//!
//! A key design decision made here is that randomness is addressed, not
//! consumed: every draw comes from a ChaCha8 [`Stream`] keyed by
//! `(seed, role)` and selected by the episode index, where the role is the
//! robot ([`ROBOT_ROLE`]) or one sensor id. Episode `i` is therefore the same
//! whichever thread runs it and however many threads there are, and the
//! robot's trajectory in episode `i` does not depend on which sensors watch
//! it or what they do: two sensor sets compared on one seed see common random
//! numbers. Each sensor's stream serves, per step, the one uniform its member
//! draws at [`Team::act`] ([`step_uniform`]), then the two uniforms of its
//! observation; whatever the member is (a host policy, a controller run by the
//! runtime, a sensor node), so that teams on one seed also share their
//! observation noise wherever they take the same views ([`Team`]).

use std::format;
use std::string::{String, ToString};
use std::vec;
use std::vec::Vec;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::blob::{reading_for_cell, Reading, SensorPose};
use crate::entropy::entropy_bits;
use crate::batch_filter::BatchFilter;
use crate::filter::{FilterError, ForwardFilter, SensorObservation};
use crate::model::Model;
use crate::{Observation, ViewAction};

/// The random stream of one role in one episode.
pub type Stream = ChaCha8Rng;

/// Role of the robot's stream; sensor roles are their ids (below 2^32).
pub const ROBOT_ROLE: u64 = 1 << 32;

/// The random stream of `role` in episode `episode` of `seed`.
pub fn stream(seed: u64, role: u64, episode: u64) -> Stream {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&role.to_le_bytes());
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(episode);
    rng
}

/// The robot's trajectory `s_0 … s_{T-1}` in episode `index` of `seed`,
/// written into `states`. It depends on nothing else.
pub fn sample_robot(model: &Model, seed: u64, index: u64, states: &mut Vec<usize>) {
    states.clear();
    let mut robot = stream(seed, ROBOT_ROLE, index);
    let mut s = model.sample_initial(&mut robot);
    for t in 0..model.horizon() {
        if t > 0 {
            s = model.sample_next(s, &mut robot);
        }
        states.push(s);
    }
}

/// What a derived seed is for. Every seed a command uses besides the user's
/// own comes from [`derive_seed`] with one of these, so no two purposes
/// share random numbers by accident.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum SeedPurpose {
    /// A greedy round's training episodes (index: the round).
    Train = 1,
    /// Initial networks (index: 0 for a plan, whose candidates start every round from the same
    /// network; the sensor id keys the stream).
    Init = 2,
    /// Episodes scoring candidates, the same for every round.
    Eval = 3,
    /// The final evaluation of a selection.
    Final = 4,
    /// The random baseline selector's choice.
    RandomSelector = 5,
    /// A round's selection re-scored on episodes that chose nothing (index: the round).
    HeldOut = 6,
    /// Episodes of a warm start by imitation (derived from the training's initial seed).
    Imitation = 7,
    /// A refinement step's training episodes (index: pass · 2^32 + position in the selection).
    Refine = 8,
    /// The rollouts distillation clusters (its own seed, never the evaluation's episodes).
    DistillRollouts = 9,
    /// The held-out rollouts of distillation's per-sensor action fidelity.
    DistillFidelity = 10,
    /// Episodes comparing two plans' selections, paired (`imas2 experiment schedules`).
    Comparison = 11,
    /// The step of each training episode that the counterfactual estimator branches at.
    Branch = 12,
    /// Episodes on which distillation decides which sensors hold one view instead of their distilled
    /// controllers (never those that then measure the blobs).
    DistillHeldViews = 13,
    /// Episodes on which a plan decides whether to sharpen its selected policies (`planner`'s
    /// `selection::sharpen`).
    Sharpening = 14,
}

/// A seed for `purpose`, derived from the user's seed (SplitMix64 mixing).
pub fn derive_seed(seed: u64, purpose: SeedPurpose, index: u64) -> u64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    mix(seed ^ mix(purpose as u64 ^ mix(index)))
}

/// What the sensors try to infer, and everything that depends on that choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The robot's type `Z`: minimise `H(Z | Y)` (the paper's experiment).
    Type,
    /// The robot's whole trajectory `X_e` (cells and type): minimise `H(X_e | Y)`.
    Trajectory,
}

impl Objective {
    /// Every objective, in the order the CLI lists them.
    pub const ALL: [Objective; 2] = [Objective::Type, Objective::Trajectory];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Type => "type",
            Objective::Trajectory => "trajectory",
        }
    }

    /// The quantity, as reports print it: `H(Z|Y)` or `H(X_e|Y)`.
    pub fn label(self) -> &'static str {
        match self {
            Objective::Type => "H(Z|Y)",
            Objective::Trajectory => "H(X_e|Y)",
        }
    }

    /// The information the sensors gain, as reports print it: `I(Z;Y)` or `I(X_e;Y)`.
    pub fn information_label(self) -> &'static str {
        match self {
            Objective::Type => "I(Z;Y)",
            Objective::Trajectory => "I(X_e;Y)",
        }
    }

    /// A filter able to score this objective.
    pub fn filter(self, model: &Model) -> ForwardFilter<'_> {
        match self {
            Objective::Type => ForwardFilter::new(model),
            Objective::Trajectory => ForwardFilter::with_trajectory_entropy(model),
        }
    }

    /// The objective's value for the filter's current posterior, in bits.
    ///
    /// # Panics
    /// For [`Objective::Trajectory`], if `filter` was not built by [`Objective::filter`].
    pub fn entropy_bits(self, filter: &mut ForwardFilter<'_>) -> f64 {
        match self {
            Objective::Type => filter.type_entropy_bits(),
            Objective::Trajectory => filter.trajectory_entropy_bits().expect("filter built by Objective::filter"),
        }
    }

    /// The objective with no sensor at all, exactly: `H(Z)`, or `H(X_e)` by
    /// the filter run over the horizon with no observation.
    pub fn prior_entropy_bits(self, model: &Model) -> f64 {
        match self {
            Objective::Type => entropy_bits(model.priors()),
            Objective::Trajectory => {
                let mut filter = self.filter(model);
                for _ in 0..model.horizon() {
                    filter.step(&[]).expect("no observation is always possible");
                }
                self.entropy_bits(&mut filter)
            }
        }
    }

    /// What a greedy selection's certificate may claim when Theorem 1's
    /// condition `holds` on the measured gains.
    pub fn certificate_statement(self, holds: bool) -> String {
        match (self, holds) {
            (Objective::Trajectory, true) => "Theorem 1's condition holds on the estimated gains (Monte-Carlo estimates, compared as points); a (1 - 1/e) guarantee would also need each round's policy to be the exact optimum, which policy-gradient training does not promise".into(),
            (Objective::Trajectory, false) => "Theorem 1's condition fails on the estimated gains: no (1 - 1/e) guarantee for this run".into(),
            (Objective::Type, h) => std::format!(
                "Theorem 1's condition {} on the estimated gains, but the theorem assumes a submodular objective and I(Z; Y) is only approximately submodular (Lemma 5): no (1 - 1/e) guarantee follows for the type objective",
                if h { "holds" } else { "fails" }
            ),
        }
    }
}

impl core::fmt::Display for Objective {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The text given names no [`Objective`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown objective {given:?}: expected type or trajectory")]
pub struct ParseObjectiveError {
    /// The text given.
    pub given: String,
}

impl core::str::FromStr for Objective {
    type Err = ParseObjectiveError;
    fn from_str(s: &str) -> Result<Self, ParseObjectiveError> {
        Objective::ALL.into_iter().find(|o| o.name() == s).ok_or_else(|| ParseObjectiveError { given: s.into() })
    }
}

/// What one episode contributes to an estimate: a single sample, where an [`Estimate`] or an
/// [`Evaluation`] is the reduction of many.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outcome {
    /// `H(Z | y)` or `H(X_e | y)` for this episode's observations, bits.
    pub entropy_bits: f64,
    /// The robot's true type.
    pub true_type: usize,
    /// The MAP type given the observations.
    pub map_type: usize,
}

impl Outcome {
    /// Each outcome's entropy, in order: the per-episode values that paired differences compare.
    pub fn entropies(outcomes: &[Outcome]) -> Vec<f64> {
        outcomes.iter().map(|o| o.entropy_bits).collect()
    }
}

/// How many standard errors an estimate's mean must lie from zero for the project to call it one
/// side of zero: a paired difference beyond it is "clearly" better or worse, within it "level". The
/// one rule of every decision made on noisy figures (a refinement step kept, a sharpening factor, a
/// halving cut, a sensor holding its static view) and of every verdict printed. At two, a true tie
/// measured on many episodes is called one side or the other about once in twenty-two times.
pub const CLEAR_STD_ERRORS: f64 = 2.0;

/// A Monte-Carlo estimate: the mean of `samples` values and its standard
/// error (sample standard deviation / √samples; 0 for fewer than two).
///
/// The one estimate of every kind of value, objectives and paired differences of them alike; what a
/// value is in is the caller's to say. [`Evaluation`] and [`Score`] are not estimates of one value:
/// they carry the MAP accuracy beside the objective.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// Mean.
    pub mean: f64,
    /// Standard error of the mean.
    pub std_error: f64,
    /// Number of values.
    pub samples: usize,
}

impl Estimate {
    /// The estimate of `values`, summed in order (so bit-identical for any
    /// thread count that produced them in order).
    pub fn of(values: impl Iterator<Item = f64> + Clone) -> Estimate {
        let (mut sum, mut n) = (0.0, 0usize);
        for v in values.clone() {
            sum += v;
            n += 1;
        }
        let nf = n.max(1) as f64;
        let mean = sum / nf;
        let var = if n > 1 { values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
        Estimate { mean, std_error: (var / nf).sqrt(), samples: n }
    }

    /// The paired difference `a − b` of two estimates on the same episodes:
    /// its standard error is that of the per-episode differences, which
    /// common random numbers make far smaller than the unpaired one.
    ///
    /// # Panics
    /// If the two slices differ in length.
    pub fn paired_difference(a: &[f64], b: &[f64]) -> Estimate {
        assert_eq!(a.len(), b.len(), "paired estimates need the same episodes");
        Estimate::of(a.iter().zip(b).map(|(x, y)| x - y))
    }

    /// Whether the mean is below zero by more than [`CLEAR_STD_ERRORS`] standard errors (for a
    /// difference `a − b` of entropies: `a` clearly better).
    pub fn clearly_negative(&self) -> bool {
        self.mean < -CLEAR_STD_ERRORS * self.std_error
    }

    /// Whether the mean is above zero by more than [`CLEAR_STD_ERRORS`] standard errors.
    pub fn clearly_positive(&self) -> bool {
        self.mean > CLEAR_STD_ERRORS * self.std_error
    }
}

/// The Monte-Carlo estimate of an objective and of MAP accuracy, with the confusion they come from:
/// the whole of what a set of [`Outcome`]s says, where an [`Estimate`] is one value's mean.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Which entropy `entropy_bits` is.
    pub objective: Objective,
    /// Number of episodes.
    pub samples: usize,
    /// Mean of `H(· | y)` over the episodes, bits.
    pub entropy_bits: f64,
    /// Standard error of that mean (sample standard deviation / √samples).
    pub std_error: f64,
    /// Fraction of episodes whose MAP type is the true type.
    pub accuracy: f64,
    /// Standard error of the accuracy.
    pub accuracy_std_error: f64,
    /// `confusion[true][predicted]` episode counts.
    pub confusion: Vec<Vec<u64>>,
    /// Type names, indexing `confusion`.
    pub type_names: Vec<String>,
}

impl Evaluation {
    /// Reduces outcomes, in order.
    pub fn from_outcomes(model: &Model, objective: Objective, outcomes: &[Outcome]) -> Evaluation {
        let k = model.type_count();
        let mut confusion = vec![vec![0u64; k]; k];
        let mut correct = 0usize;
        for o in outcomes {
            confusion[o.true_type][o.map_type] += 1;
            correct += (o.true_type == o.map_type) as usize;
        }
        let entropy = Estimate::of(outcomes.iter().map(|o| o.entropy_bits));
        let nf = outcomes.len().max(1) as f64;
        let accuracy = correct as f64 / nf;
        Evaluation {
            objective,
            samples: outcomes.len(),
            entropy_bits: entropy.mean,
            std_error: entropy.std_error,
            accuracy,
            accuracy_std_error: (accuracy * (1.0 - accuracy) / nf).sqrt(),
            confusion,
            type_names: model.type_names().to_vec(),
        }
    }
}

/// What reports record of an [`Evaluation`]: the objective, its standard
/// error and the MAP accuracy (so not an [`Estimate`], which is of one value).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Objective, bits.
    pub entropy_bits: f64,
    /// Standard error.
    pub std_error: f64,
    /// MAP accuracy.
    pub accuracy: f64,
}

impl From<&Evaluation> for Score {
    fn from(e: &Evaluation) -> Score {
        Score { entropy_bits: e.entropy_bits, std_error: e.std_error, accuracy: e.accuracy }
    }
}

/// The pose of sensor position `sensor` written into its blob: its cell, the grid, the scenario's
/// cell size ([`Model::cell_size_mm`]), heading 0 (the sensor's x axis points east).
pub fn sensor_pose(model: &Model, sensor: usize) -> SensorPose {
    let s = &model.sensors()[sensor];
    SensorPose { cell_x: s.cell.0, cell_y: s.cell.1, grid_width: model.width(), grid_height: model.height(), cell_size_mm: model.cell_size_mm(), heading_mrad: 0 }
}

/// A controller blob's pose or view radius contradicts the scenario's sensor.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the blob's {field} is {blob}, the scenario's sensor {sensor} has {scenario}")]
pub struct PoseMismatch {
    /// Sensor id.
    pub sensor: u32,
    /// The field that differs (`cell`, `grid`, `cell_size_mm`, `heading_mrad`, `view_radius`).
    pub field: &'static str,
    /// Its value in the blob.
    pub blob: String,
    /// Its value for the scenario.
    pub scenario: String,
}

/// The one check of a blob's geometry against the scenario, for every host that runs blobs
/// (`evaluate --controllers fsc`, `sim-host`, `golden`): its pose must be [`sensor_pose`] of sensor
/// position `sensor` and its view radius the sensor's, or the readings the host makes would mean
/// other cells to the controller than to the model.
pub fn check_blob_pose(model: &Model, sensor: usize, pose: &SensorPose, view_radius: u16) -> Result<(), PoseMismatch> {
    let want = sensor_pose(model, sensor);
    let s = &model.sensors()[sensor];
    let differ = |field: &'static str, blob: String, scenario: String| Err(PoseMismatch { sensor: s.id, field, blob, scenario });
    if (pose.cell_x, pose.cell_y) != (want.cell_x, want.cell_y) {
        return differ("cell", format!("[{}, {}]", pose.cell_x, pose.cell_y), format!("[{}, {}]", want.cell_x, want.cell_y));
    }
    if (pose.grid_width, pose.grid_height) != (want.grid_width, want.grid_height) {
        return differ("grid", format!("{} × {}", pose.grid_width, pose.grid_height), format!("{} × {}", want.grid_width, want.grid_height));
    }
    if pose.cell_size_mm != want.cell_size_mm {
        return differ("cell_size_mm", pose.cell_size_mm.to_string(), want.cell_size_mm.to_string());
    }
    if pose.heading_mrad != want.heading_mrad {
        return differ("heading_mrad", pose.heading_mrad.to_string(), want.heading_mrad.to_string());
    }
    if view_radius != s.radius {
        return differ("view_radius", view_radius.to_string(), s.radius.to_string());
    }
    Ok(())
}

/// The front-end reading that produces observation `o` for a sensor at `pose`.
pub fn reading_for(model: &Model, pose: &SensorPose, o: Observation) -> Reading {
    match o.cell() {
        None => Reading::NOTHING,
        Some(cell) => {
            let (x, y) = model.cell_xy(cell);
            reading_for_cell(pose, x, y)
        }
    }
}

/// The uniform member `k` of a [`Team`] draws from its stream at every step, in
/// [`act`](Team::act): a policy picks its view with it, a member that picks its views
/// otherwise (a controller with a generator of its own) draws it all the same and leaves it unused.
pub fn step_uniform(stream: &mut Stream) -> f64 {
    stream.random()
}

/// The seed of a member that picks its views with a generator of its own (a controller, on the host
/// or on a sensor node), from its stream at the start of an episode: the first word of a sibling
/// stream (same key, another stream number), so that seeding it draws nothing from `stream` and
/// has nothing in common with what `stream` draws.
pub fn controller_seed(stream: &Stream) -> u32 {
    let mut sibling = stream.clone();
    sibling.set_stream(stream.get_stream() | 1 << 63);
    sibling.set_word_pos(0);
    sibling.random()
}

/// The sensors of an episode, as the world sees them: member `k` is model
/// sensor `sensors()[k]` and draws from `streams[k]`, the stream of its id.
///
/// Per episode the world calls [`begin`](Self::begin), then per step
/// [`act`](Self::act), samples each acting member's observation from its
/// stream, and calls [`observe`](Self::observe). Members act, observe and are
/// fused in member order.
///
/// A key design decision is that every member draws the same from its stream whatever it is: nothing
/// in `begin` ([`controller_seed`] seeds a controller without drawing) and exactly one
/// [`step_uniform`] per step in `act`. The observations are drawn from the same streams after it,
/// so two teams on one seed see the same robot and the same observation noise wherever they take
/// the same views, and their outcomes pair: a team of controllers that hold fixed views scores, episode
/// by episode, exactly as the fixed views played by host policies.
pub trait Team {
    /// Why a member could not go on.
    type Error: From<FilterError>;
    /// Model positions of the members.
    fn sensors(&self) -> &[usize];
    /// Starts `episode`; member `k` may read `streams[k]` (draws nothing from it: see the trait's doc).
    fn begin(&mut self, episode: u64, streams: &mut [Stream]) -> Result<(), Self::Error>;
    /// Each member's view at step `t`, or `None` for a member that takes no part; member `k` draws one
    /// [`step_uniform`] from `streams[k]`, acting or not.
    fn act(&mut self, t: usize, streams: &mut [Stream], views: &mut [Option<ViewAction>]) -> Result<(), Self::Error>;
    /// Member `k` observed `observations[k]` (`None` where it took no part);
    /// sets `fused[k]` (preset to whether it acted) to whether that
    /// observation reaches the filter.
    fn observe(&mut self, t: usize, views: &[Option<ViewAction>], observations: &[Option<Observation>], fused: &mut [bool]) -> Result<(), Self::Error>;
}

/// One world: the model, the objective, the filter and the buffers an
/// episode needs, reused from one episode to the next.
pub struct World<'m> {
    model: &'m Model,
    objective: Objective,
    filter: ForwardFilter<'m>,
    episode: Episode,
}

/// The buffers of the episode being played.
#[derive(Default)]
struct Episode {
    states: Vec<usize>,
    streams: Vec<Stream>,
    views: Vec<Option<ViewAction>>,
    observations: Vec<Option<Observation>>,
    fused: Vec<bool>,
    step: Vec<SensorObservation>,
}

impl<'m> World<'m> {
    /// A world of `model` scored by `objective`.
    pub fn new(model: &'m Model, objective: Objective) -> World<'m> {
        World { model, objective, filter: objective.filter(model), episode: Episode::default() }
    }

    /// Runs episode `episode` of `seed` with `team`; after every filter step
    /// calls `after_step(t, filter)`.
    pub fn run<T: Team + ?Sized>(&mut self, team: &mut T, seed: u64, episode: u64, mut after_step: impl FnMut(usize, &mut ForwardFilter<'m>)) -> Result<Outcome, T::Error> {
        let filter = &mut self.filter;
        filter.reset();
        self.episode.play(self.model, team, seed, episode, |t, step| {
            filter.step(step)?;
            after_step(t, filter);
            Ok(())
        })?;
        Ok(Outcome { entropy_bits: self.objective.entropy_bits(filter), true_type: self.model.state_type(self.episode.states[0]), map_type: filter.map_type() })
    }

    /// Runs episodes `episodes` of `seed` with `team`, one after the other exactly as [`run`](Self::run)
    /// does (the same draws, the same team calls), and scores them together: for the type objective
    /// through `filter`, [`BatchFilter::lanes`] episodes per pass, which gives each episode the numbers
    /// [`run`](Self::run) gives it. An observation the model calls impossible is reported after its pass
    /// has been played, not at its step. The trajectory objective scores each episode as `run` does.
    pub fn run_batch<T: Team + ?Sized>(&mut self, team: &mut T, seed: u64, episodes: std::ops::Range<u64>, filter: &mut BatchFilter<'m>) -> Result<Vec<Outcome>, T::Error> {
        match self.objective {
            Objective::Trajectory => return episodes.map(|e| self.run(team, seed, e, |_, _| ())).collect(),
            // Below: the type objective's batched filter.
            Objective::Type => {}
        }
        let (model, lanes) = (self.model, filter.lanes());
        let mut outcomes = Vec::with_capacity((episodes.end - episodes.start) as usize);
        let (mut steps, mut true_types, mut entropies, mut map_types) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut first = episodes.start;
        while first < episodes.end {
            let count = lanes.min((episodes.end - first) as usize);
            // steps[t]: every lane's fused observations of step t.
            steps.iter_mut().for_each(|s: &mut Vec<(usize, SensorObservation)>| s.clear());
            true_types.clear();
            for lane in 0..count {
                self.episode.play(model, team, seed, first + lane as u64, |t, step| {
                    if steps.len() <= t {
                        steps.resize_with(t + 1, Vec::new);
                    }
                    steps[t].extend(step.iter().map(|&o| (lane, o)));
                    Ok(())
                })?;
                true_types.push(model.state_type(self.episode.states[0]));
            }
            filter.reset();
            for step in steps.iter().take(model.horizon()) {
                filter.step(step).map_err(|(_, e)| T::Error::from(e))?;
            }
            filter.type_entropies_bits(&mut entropies);
            filter.map_types(&mut map_types);
            outcomes.extend((0..count).map(|k| Outcome { entropy_bits: entropies[k], true_type: true_types[k], map_type: map_types[k] }));
            first += count as u64;
        }
        Ok(outcomes)
    }


    /// The robot's trajectory in the last episode run.
    pub fn states(&self) -> &[usize] {
        &self.episode.states
    }

    /// The model.
    pub fn model(&self) -> &'m Model {
        self.model
    }
}

impl Episode {
    /// The one episode loop: plays episode `episode` of `seed` with `team` and hands each step's fused
    /// observations to `fuse(t, observations)`.
    fn play<T: Team + ?Sized>(&mut self, model: &Model, team: &mut T, seed: u64, episode: u64, mut fuse: impl FnMut(usize, &[SensorObservation]) -> Result<(), T::Error>) -> Result<(), T::Error> {
        sample_robot(model, seed, episode, &mut self.states);
        let n = team.sensors().len();
        self.streams.clear();
        self.streams.extend(team.sensors().iter().map(|&s| stream(seed, model.sensors()[s].id as u64, episode)));
        self.views.clear();
        self.views.resize(n, None);
        self.observations.clear();
        self.observations.resize(n, None);
        self.fused.clear();
        self.fused.resize(n, false);
        team.begin(episode, &mut self.streams)?;
        for t in 0..self.states.len() {
            let s = self.states[t];
            team.act(t, &mut self.streams, &mut self.views)?;
            for k in 0..n {
                let sensor = team.sensors()[k];
                self.observations[k] = self.views[k].map(|a| model.sample_observation(sensor, a, s, &mut self.streams[k]));
                self.fused[k] = self.views[k].is_some();
            }
            team.observe(t, &self.views, &self.observations, &mut self.fused)?;
            self.step.clear();
            for k in 0..n {
                if let (true, Some(action), Some(observation)) = (self.fused[k], self.views[k], self.observations[k]) {
                    self.step.push(SensorObservation { sensor: team.sensors()[k], action, observation });
                }
            }
            fuse(t, &self.step)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::builtin;

    #[test]
    fn trajectory_prior_is_the_unobserved_filter_for_every_episode() {
        let model = Model::new(&builtin("tiny").unwrap()).unwrap();
        let prior = Objective::Trajectory.prior_entropy_bits(&model);
        assert!(prior > Objective::Type.prior_entropy_bits(&model));
        struct Nobody;
        impl Team for Nobody {
            type Error = FilterError;
            fn sensors(&self) -> &[usize] {
                &[]
            }
            fn begin(&mut self, _: u64, _: &mut [Stream]) -> Result<(), FilterError> {
                Ok(())
            }
            fn act(&mut self, _: usize, _: &mut [Stream], _: &mut [Option<ViewAction>]) -> Result<(), FilterError> {
                Ok(())
            }
            fn observe(&mut self, _: usize, _: &[Option<ViewAction>], _: &[Option<Observation>], _: &mut [bool]) -> Result<(), FilterError> {
                Ok(())
            }
        }
        let mut world = World::new(&model, Objective::Trajectory);
        for e in 0..5 {
            assert_eq!(world.run(&mut Nobody, 3, e, |_, _| ()).unwrap().entropy_bits, prior);
        }
    }

    #[test]
    fn paired_difference_is_the_estimate_of_differences() {
        let a = [1.0, 2.0, 4.0];
        let b = [0.5, 1.5, 3.0];
        let d = Estimate::paired_difference(&a, &b);
        assert!((d.mean - (0.5 + 0.5 + 1.0) / 3.0).abs() < 1e-15);
        assert_eq!(d.samples, 3);
        // Differences 0.5, 0.5, 1.0: sample variance 1/12, s.e. sqrt(1/36).
        assert!((d.std_error - (1.0f64 / 36.0).sqrt()).abs() < 1e-15);
        assert_eq!(Estimate::of([2.0].into_iter()).std_error, 0.0);
    }
}
