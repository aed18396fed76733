//! Sensors acting in batches of episodes, and the episodes they share.
//!
//! A key design decision made here is the [`Pool`]: the robot's trajectory
//! and the frozen sensors' records in episode `i` do not depend on the
//! candidate under training (see [`shared::world`]), so a greedy round
//! samples them once, for all its `N · M` training episodes, and every
//! candidate of the round trains on the same episodes. Iteration `τ` uses
//! pool episodes `τM … (τ+1)M − 1`: every iteration still sees fresh samples,
//! exactly as in the paper, but the frozen LSTMs run once per round instead of
//! once per candidate and iteration, and candidates are compared on common
//! random numbers.
//!
//! Batches replay [`shared::world::World::run`]'s draws exactly (the same
//! streams, in the same order per sensor), a batch of episodes in lockstep
//! so that one `sgemm` per step serves the whole batch; a test holds the two
//! to the same numbers.

use std::ops::Range;

use rand::Rng;
use rayon::prelude::*;
use shared::batch_filter::{BatchFilter, LANES};
use shared::filter::{ForwardFilter, SensorObservation};
use shared::model::Model;
use shared::world::{sample_robot, stream, Objective, Outcome, Stream};
use shared::{Observation, ViewAction};

use crate::training::lstm::{InputTable, Lstm, TokenMap, Trace, ACTIONS, START_TOKEN};
use crate::policy::{draw_action, smooth, SensingPolicy};

/// Episodes sampled together by one worker.
const CHUNK: usize = 128;
/// The robot's trajectories and a fixed set of sensors' records over a
/// contiguous range of episodes of one seed.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pool {
    seed: u64,
    first: u64,
    count: usize,
    horizon: usize,
    sensors: Vec<usize>,
    states: Vec<u32>,
    actions: Vec<ViewAction>,
    observations: Vec<Observation>,
}

impl Pool {
    /// Samples episodes `first .. first + count` of `seed` with `sensors`
    /// (model position, policy) acting. Parallel, and identical for any
    /// number of threads.
    pub fn generate(model: &Model, seed: u64, sensors: &[(usize, &Lstm)], first: u64, count: usize) -> Pool {
        let horizon = model.horizon();
        let n = sensors.len();
        let chunks: Vec<(Vec<u32>, Vec<ViewAction>, Vec<Observation>)> = (0..count.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let start = c * CHUNK;
                let len = CHUNK.min(count - start);
                let episodes = first + start as u64..first + (start + len) as u64;
                let mut states = Vec::with_capacity(len * horizon);
                let mut path = Vec::with_capacity(horizon);
                for e in episodes.clone() {
                    sample_robot(model, seed, e, &mut path);
                    states.extend(path.iter().map(|&s| s as u32));
                }
                let mut actions = vec![ViewAction::NW; len * horizon * n];
                let mut observations = vec![Observation::NULL; len * horizon * n];
                let mut rollout = Rollout::default();
                for (k, &(sensor, lstm)) in sensors.iter().enumerate() {
                    rollout.run(model, lstm, sensor, seed, episodes.clone(), |b, t| states[b * horizon + t] as usize);
                    for b in 0..len {
                        for t in 0..horizon {
                            actions[(b * horizon + t) * n + k] = rollout.record.actions[t * len + b];
                            observations[(b * horizon + t) * n + k] = rollout.record.observations[t * len + b];
                        }
                    }
                }
                (states, actions, observations)
            })
            .collect();
        let mut pool = Pool {
            seed,
            first,
            count,
            horizon,
            sensors: sensors.iter().map(|s| s.0).collect(),
            states: Vec::with_capacity(count * horizon),
            actions: Vec::with_capacity(count * horizon * n),
            observations: Vec::with_capacity(count * horizon * n),
        };
        for (s, a, o) in chunks {
            pool.states.extend(s);
            pool.actions.extend(a);
            pool.observations.extend(o);
        }
        pool
    }

    /// The pool as a file ([`shared::run::to_checked_postcard`]).
    pub fn to_bytes(&self) -> Vec<u8> {
        shared::run::to_checked_postcard(self)
    }

    /// A pool written by [`to_bytes`](Self::to_bytes) for `model`, refused with the reason when its
    /// checksum fails or it does not fit the model (a state, sensor or observation out of range, a
    /// length that does not match its counts).
    pub fn from_bytes(bytes: &[u8], model: &Model) -> Result<Pool, String> {
        let pool: Pool = shared::run::from_checked_postcard(bytes)?;
        let n = pool.sensors.len();
        let steps = pool.count.checked_mul(pool.horizon).ok_or("its episode count overflows")?;
        if pool.horizon != model.horizon() {
            return Err(format!("horizon {}, the scenario's is {}", pool.horizon, model.horizon()));
        }
        if pool.states.len() != steps || pool.actions.len() != steps * n || pool.observations.len() != steps * n {
            return Err(format!("{} episodes of {} steps with {n} sensors, but {} states, {} actions and {} observations", pool.count, pool.horizon, pool.states.len(), pool.actions.len(), pool.observations.len()));
        }
        if let Some(s) = pool.sensors.iter().find(|&&s| s >= model.sensors().len()) {
            return Err(format!("sensor position {s}, the scenario has {} sensors", model.sensors().len()));
        }
        if let Some(s) = pool.states.iter().find(|&&s| s as usize >= model.state_count()) {
            return Err(format!("state {s}, the scenario has {}", model.state_count()));
        }
        if let Some(o) = pool.observations.iter().find(|o| o.0 as usize >= model.observation_count()) {
            return Err(format!("observation {}, the scenario's alphabet has {}", o.0, model.observation_count()));
        }
        Ok(pool)
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether the pool holds no episode.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The seed its episodes come from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Global index of pool episode `e`.
    pub fn episode_index(&self, e: usize) -> u64 {
        self.first + e as u64
    }

    /// Model positions of the pooled sensors.
    pub fn sensors(&self) -> &[usize] {
        &self.sensors
    }

    /// State of pool episode `e` at step `t`.
    pub fn state(&self, e: usize, t: usize) -> usize {
        self.states[e * self.horizon + t] as usize
    }

    /// The pooled sensors' actions and observations in episode `e` at step `t`.
    pub fn record(&self, e: usize, t: usize) -> (&[ViewAction], &[Observation]) {
        let n = self.sensors.len();
        let i = (e * self.horizon + t) * n;
        (&self.actions[i..i + n], &self.observations[i..i + n])
    }
}

/// The episodes one training run draws from: `count` episodes of one seed with a fixed set of frozen
/// sensors acting, handed out a batch at a time ([`batch`](Self::batch)).
///
/// A key design decision is that where they are held is not the caller's concern: when all of them fit
/// in a quarter of the memory available (and at most [`WHOLE_POOL_BYTES`]) they are sampled once, up
/// front, as one [`Pool`] that every candidate of a round shares; otherwise they are sampled a block
/// at a time as training reaches them, the last few blocks kept for the candidates training beside
/// each other. Episode `i` is the same either way (it depends only on the seed, `i` and the frozen
/// sensors), so what is trained does not depend on the memory of the machine; only the time spent
/// sampling again does.
pub struct Episodes<'a> {
    model: &'a Model,
    seed: u64,
    frozen: Vec<(usize, &'a Lstm)>,
    sensors: Vec<usize>,
    count: usize,
    /// Episodes per block: a whole number of batches.
    block: usize,
    whole: Option<Pool>,
    recent: std::sync::Mutex<std::collections::VecDeque<(usize, std::sync::Arc<Pool>)>>,
}

/// The most bytes of episodes sampled up front ([`Episodes`]).
pub const WHOLE_POOL_BYTES: f64 = 4.0 * (1u64 << 30) as f64;
/// The bytes of one block of episodes sampled as training reaches it ([`Episodes`]).
const BLOCK_BYTES: f64 = 64.0 * (1u64 << 20) as f64;

/// A batch of [`Episodes`]: a pool, and where in it the batch's first episode is.
pub struct Batch<'a> {
    pool: BatchPool<'a>,
    /// Pool position of the batch's first episode.
    pub first: usize,
}

enum BatchPool<'a> {
    Whole(&'a Pool),
    Block(std::sync::Arc<Pool>),
}

impl std::ops::Deref for Batch<'_> {
    type Target = Pool;
    fn deref(&self) -> &Pool {
        match &self.pool {
            BatchPool::Whole(pool) => pool,
            BatchPool::Block(pool) => pool,
        }
    }
}

impl<'a> Episodes<'a> {
    /// Episodes `0 .. count` of `seed` with the `frozen` sensors (model position, policy) acting,
    /// handed out in batches of `batch` episodes.
    pub fn new(model: &'a Model, seed: u64, frozen: &[(usize, &'a Lstm)], count: usize, batch: usize) -> Self {
        Self::within(model, seed, frozen, count, batch, Self::whole_limit(), BLOCK_BYTES)
    }

    /// The most bytes held whole: a quarter of the memory available, at most [`WHOLE_POOL_BYTES`].
    fn whole_limit() -> f64 {
        shared::run::available_memory().map_or(WHOLE_POOL_BYTES, |a| (a as f64 / 4.0).min(WHOLE_POOL_BYTES))
    }

    /// The most bytes [`new`](Self::new) would hold at once for `count` episodes with `frozen` sensors in
    /// batches of `batch`, without sampling them.
    pub fn resident_estimate(horizon: usize, frozen: usize, count: usize, batch: usize) -> f64 {
        let per = Self::bytes_per_episode(horizon, frozen);
        match count as f64 * per <= Self::whole_limit() {
            true => count as f64 * per,
            false => (rayon::current_num_threads() + 1) as f64 * BLOCK_BYTES.max(batch as f64 * per),
        }
    }

    /// [`new`](Self::new) with the episodes held whole up to `whole_bytes`, else in blocks of about `block_bytes`.
    pub fn within(model: &'a Model, seed: u64, frozen: &[(usize, &'a Lstm)], count: usize, batch: usize, whole_bytes: f64, block_bytes: f64) -> Self {
        let batch = batch.max(1);
        let bytes = Self::bytes_per_episode(model.horizon(), frozen.len());
        let whole = (count as f64 * bytes <= whole_bytes).then(|| Pool::generate(model, seed, frozen, 0, count));
        let block = ((block_bytes / bytes / batch as f64) as usize).max(1) * batch;
        Episodes { model, seed, frozen: frozen.to_vec(), sensors: frozen.iter().map(|f| f.0).collect(), count, block, whole, recent: Default::default() }
    }

    /// The episodes of `pool`, held whole (as sampled elsewhere, e.g. by the process that wrote it).
    pub fn of_pool(model: &'a Model, pool: Pool) -> Self {
        Episodes { model, seed: pool.seed, frozen: Vec::new(), sensors: pool.sensors.clone(), count: pool.count, block: pool.count.max(1), whole: Some(pool), recent: Default::default() }
    }

    /// What one episode of `horizon` steps with `frozen` sensors takes in a [`Pool`]: the robot's state
    /// per step (4 bytes) and each frozen sensor's action and observation (3 bytes).
    pub fn bytes_per_episode(horizon: usize, frozen: usize) -> f64 {
        horizon as f64 * (4.0 + 3.0 * frozen as f64)
    }

    /// The most bytes these episodes hold at once.
    pub fn resident_bytes(&self) -> f64 {
        let per = Self::bytes_per_episode(self.model.horizon(), self.sensors.len());
        match self.whole {
            Some(_) => self.count as f64 * per,
            None => self.kept_blocks() as f64 * self.block as f64 * per,
        }
    }

    fn kept_blocks(&self) -> usize {
        rayon::current_num_threads() + 1
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there is no episode.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Model positions of the frozen sensors.
    pub fn sensors(&self) -> &[usize] {
        &self.sensors
    }

    /// All the episodes as one pool, when they are held whole.
    pub fn whole(&self) -> Option<&Pool> {
        self.whole.as_ref()
    }

    /// Episodes `first .. first + m`.
    ///
    /// # Panics
    /// If they run past [`len`](Self::len), or when held in blocks, if they cross a block (a batch
    /// of the size given to [`new`](Self::new) never does).
    pub fn batch(&self, first: usize, m: usize) -> Batch<'_> {
        assert!(first + m <= self.count, "{} episodes have none at {first}..{}", self.count, first + m);
        if let Some(pool) = &self.whole {
            return Batch { pool: BatchPool::Whole(pool), first };
        }
        let start = first / self.block * self.block;
        assert!(first + m <= start + self.block, "episodes {first}..{} cross a block of {}", first + m, self.block);
        let found = self.recent.lock().expect("no panic while held").iter().find(|(s, _)| *s == start).map(|(_, p)| p.clone());
        let pool = found.unwrap_or_else(|| {
            // Sampled outside the lock: two trainers may both sample a block, and both get the same episodes.
            let pool = std::sync::Arc::new(Pool::generate(self.model, self.seed, &self.frozen, start as u64, self.block.min(self.count - start)));
            let mut recent = self.recent.lock().expect("no panic while held");
            if !recent.iter().any(|(s, _)| *s == start) {
                if recent.len() >= self.kept_blocks() {
                    recent.pop_front();
                }
                recent.push_back((start, pool.clone()));
            }
            pool
        });
        Batch { pool: BatchPool::Block(pool), first: first - start }
    }
}

/// What one sensor did in a batch of episodes, step-major: entry `t · batch + b`
/// is step `t` of batch episode `b`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Record {
    /// Episodes in the batch.
    pub batch: usize,
    /// Actions taken.
    pub actions: Vec<ViewAction>,
    /// Observations received.
    pub observations: Vec<Observation>,
}

impl Record {
    /// The tokens the policy was fed, step-major: the start token at step 0,
    /// then the previous step's (action, observation).
    pub fn tokens(&self, map: &TokenMap) -> Vec<u32> {
        let steps = self.actions.len() / self.batch.max(1);
        let mut tokens = vec![START_TOKEN; self.batch];
        let fed = (steps.saturating_sub(1)) * self.batch;
        tokens.extend(self.actions[..fed].iter().zip(&self.observations[..fed]).map(|(&a, &o)| map.token(a, o)));
        tokens
    }
}

/// The per-episode random streams of a batch and the tokens they produce.
///
/// Every backend samples through this one type, so given the same action
/// probabilities all backends draw the same actions and observations, and
/// they draw exactly as [`shared::world::World::run`] does.
#[derive(Default)]
pub struct Draws {
    rngs: Vec<Stream>,
    tokens: Vec<u32>,
    sensor: usize,
    map: Option<TokenMap>,
    forced: Vec<Vec<ViewAction>>,
}

impl Draws {
    /// Starts `episodes` of `seed` for model sensor `sensor`: clears `record`
    /// and sets every episode's first token to the start token.
    pub fn start(&mut self, model: &Model, sensor: usize, seed: u64, episodes: impl IntoIterator<Item = u64>, record: &mut Record) {
        let id = model.sensors()[sensor].id as u64;
        self.sensor = sensor;
        self.map = Some(TokenMap::of(model, sensor));
        self.rngs.clear();
        self.rngs.extend(episodes.into_iter().map(|e| stream(seed, id, e)));
        self.tokens.clear();
        self.tokens.resize(self.rngs.len(), START_TOKEN);
        self.forced.clear();
        record.batch = self.rngs.len();
        record.actions.clear();
        record.observations.clear();
    }

    /// After [`start`](Self::start): batch episode `k` takes `actions[t]` at steps `t < actions.len()`
    /// instead of drawing them. The draw is still made and thrown away, so the episode's stream goes on
    /// exactly as without the forcing.
    pub fn force(&mut self, k: usize, actions: Vec<ViewAction>) {
        if self.forced.len() < self.rngs.len() {
            self.forced.resize(self.rngs.len(), Vec::new());
        }
        self.forced[k] = actions;
    }

    /// The tokens to feed at the coming step, one per episode.
    pub fn tokens(&self) -> &[u32] {
        &self.tokens
    }

    /// Step `t`: draws each episode's action from `probs` (`batch × 4`),
    /// samples its observation with the robot in `state(b, t)`, appends both
    /// to `record` and sets the next tokens.
    pub fn step(&mut self, model: &Model, t: usize, probs: &[f32], state: impl Fn(usize, usize) -> usize, record: &mut Record) {
        let map = self.map.expect("Draws::start before Draws::step");
        for (k, rng) in self.rngs.iter_mut().enumerate() {
            let p = &probs[k * ACTIONS..(k + 1) * ACTIONS];
            let p = [p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64];
            let drawn = draw_action(&p, rng.random());
            let action = self.forced.get(k).and_then(|f| f.get(t)).copied().unwrap_or(drawn);
            let o = model.sample_observation(self.sensor, action, state(k, t), rng);
            record.actions.push(action);
            record.observations.push(o);
            self.tokens[k] = map.token(action, o);
        }
    }
}

/// `teacher` acting as sensor position `sensor` in `episodes` of `seed`,
/// the robot being in `state(b, t)`: its actions drawn through [`Draws`],
/// so exactly as the world loop would draw them.
pub fn teach(model: &Model, teacher: &dyn SensingPolicy, sensor: usize, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) -> Record {
    let b = (episodes.end - episodes.start) as usize;
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, seed, episodes, &mut record);
    let mut memories: Vec<Vec<f32>> = (0..b).map(|_| vec![0.0; teacher.memory_len()]).collect();
    memories.iter_mut().for_each(|m| teacher.reset(m));
    let mut probs = vec![0.0f32; b * ACTIONS];
    for t in 0..model.horizon() {
        for (k, m) in memories.iter().enumerate() {
            let p = teacher.action_probabilities(m);
            for a in 0..ACTIONS {
                probs[k * ACTIONS + a] = p[a] as f32;
            }
        }
        draws.step(model, t, &probs, &state, &mut record);
        for (k, m) in memories.iter_mut().enumerate() {
            let i = t * b + k;
            teacher.observe(m, record.actions[i], record.observations[i]);
        }
    }
    record
}

/// Expected entropies (bits) closer than this to the least are ties for [`teach_myopic`]: far above the
/// rounding of a sum of a few hundred terms, far below any gain a view could show.
const TIE_BITS: f64 = 1e-12;

/// [`teach`] with the myopic policy of sensor position `sensor` (smoothed by `smoothing`, as
/// [`crate::policy::Smoothed`]) as the teacher, its beliefs kept for all episodes side by side in
/// [`BatchFilter`]s instead of one belief per episode.
///
/// A key design decision: the policy needs the predicted belief only at the cells its four views cover,
/// and per type its total (the posterior's: a prediction keeps each type's mass), so each step reads
/// those few states' predictions off the filter ([`BatchFilter::predicted_mass`]) and the filter's one
/// sweep per step serves every episode. The per-episode policy converts, updates and predicts a whole
/// belief per episode and step; at a 100×100 site this takes the warm start's wall time down about
/// five times (BENCHMARKS.md).
///
/// The beliefs are `f64` where [`Myopic`](crate::policy::myopic::Myopic)'s memory is `f32`: the views are the
/// same but where two views' expected entropies lie within rounding of each other (a test holds every
/// choice to the least expected entropy of a dense `f64` filter of the sensor's history). Among views
/// tied within [`TIE_BITS`] it draws evenly, where the per-episode policy breaks ties by its rounding.
pub fn teach_myopic(model: &Model, sensor: usize, objective: Objective, smoothing: f64, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) -> Record {
    let b = (episodes.end - episodes.start) as usize;
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, seed, episodes, &mut record);
    let myopic = crate::policy::myopic::Myopic::for_objective(model, sensor, objective);
    let (nf, nt) = (model.free_cell_count(), model.type_count());
    // The free cells some view covers, and where each view's cells are among them.
    let views = myopic.view_free_cells();
    let mut covered: Vec<usize> = views.iter().flatten().copied().collect();
    covered.sort_unstable();
    covered.dedup();
    let positions = views.each_ref().map(|cells| cells.iter().map(|f| covered.binary_search(f).expect("covered")).collect::<Vec<usize>>());
    let mut filters: Vec<BatchFilter> = (0..b).step_by(LANES).map(|first| BatchFilter::new(model, LANES.min(b - first))).collect();
    // Per filter, type-major then covered cell, lane innermost.
    let mut masses = vec![0.0; nt * covered.len() * LANES];
    let mut probs = vec![0.0f32; b * ACTIONS];
    let mut observations = Vec::with_capacity(LANES);
    for t in 0..model.horizon() {
        for (c, filter) in filters.iter_mut().enumerate() {
            let lanes = filter.lanes();
            for z in 0..nt {
                for (k, &f) in covered.iter().enumerate() {
                    filter.predicted_mass(z * nf + f, &mut masses[(z * covered.len() + k) * lanes..][..lanes]);
                }
            }
            let posteriors = filter.type_posteriors();
            for lane in 0..lanes {
                let expected = myopic.expected_per_view_from(&posteriors[lane * nt..(lane + 1) * nt], |a, z, i| masses[(z * covered.len() + positions[a][i]) * lanes + lane]);
                // Views within rounding of the least are ties, and the teacher is indifferent among them:
                // its probability is spread over them evenly. (Where no view holds any of the belief all
                // four tie; the per-episode policy breaks such ties by its rounding, in effect at random,
                // and a student copying one fixed view there learned a worse policy.)
                let least = expected.iter().copied().fold(f64::INFINITY, f64::min);
                let tied = expected.map(|h| h <= least + TIE_BITS);
                let share = 1.0 / tied.iter().filter(|&&t| t).count() as f64;
                let k = c * LANES + lane;
                let smoothed = smooth(tied.map(|t| if t { share } else { 0.0 }), smoothing);
                for (p, s) in probs[k * ACTIONS..(k + 1) * ACTIONS].iter_mut().zip(smoothed) {
                    *p = s as f32;
                }
            }
        }
        draws.step(model, t, &probs, &state, &mut record);
        for (c, filter) in filters.iter_mut().enumerate() {
            observations.clear();
            observations.extend((0..filter.lanes()).map(|lane| {
                let i = t * b + c * LANES + lane;
                (lane, SensorObservation { sensor, action: record.actions[i], observation: record.observations[i] })
            }));
            filter.step(&observations).expect("a model's own record is possible");
        }
    }
    record
}

/// The myopic policy of sensor position `sensor` on the team's belief, acting in pool episodes
/// `first..first + m`: at each step it takes the view of least expected `H(Z)` given everything it and
/// the pool's sensors saw before that step, with a share `smoothing` of its probability spread evenly
/// over the views (as [`crate::policy::Smoothed`]). Its actions are drawn through [`Draws`] as
/// [`teach`]'s are.
///
/// A sensor cannot follow it, since it does not see the others' records; imitated from the sensor's own
/// history, it teaches the sensor where the frozen sensors tend to look already.
pub fn teach_on_team_belief(model: &Model, sensor: usize, objective: Objective, smoothing: f64, pool: &Pool, first: usize, m: usize) -> Record {
    let mut draws = Draws::default();
    let mut record = Record::default();
    draws.start(model, sensor, pool.seed(), pool.episode_index(first)..pool.episode_index(first + m), &mut record);
    let myopic = crate::policy::myopic::Myopic::for_objective(model, sensor, objective);
    let mut beliefs: Vec<Vec<f64>> = (0..m).map(|_| model.initial().to_vec()).collect();
    let mut probs = vec![0.0f32; m * ACTIONS];
    for t in 0..model.horizon() {
        for (k, belief) in beliefs.iter().enumerate() {
            let best = myopic.best_view(belief).index();
            let smoothed = smooth(std::array::from_fn(|a| if a == best { 1.0 } else { 0.0 }), smoothing);
            for (p, s) in probs[k * ACTIONS..(k + 1) * ACTIONS].iter_mut().zip(smoothed) {
                *p = s as f32;
            }
        }
        draws.step(model, t, &probs, |b, t| pool.state(first + b, t), &mut record);
        for (k, belief) in beliefs.iter_mut().enumerate() {
            let i = t * m + k;
            let own = SensorObservation { sensor, action: record.actions[i], observation: record.observations[i] };
            let mut seen = vec![own];
            step_observations(pool, first + k, &[], k, t, |o| seen.push(o));
            crate::policy::myopic::Myopic::fold(model, belief, seen);
        }
    }
    record
}

/// One native LSTM acting in a batch of episodes: what it did and the
/// recorded forward pass.
#[derive(Default)]
pub struct Rollout {
    /// The forward pass, for back-propagation.
    pub trace: Trace,
    /// Input rows of the tokens met.
    pub table: InputTable,
    /// Actions and observations.
    pub record: Record,
    draws: Draws,
}

impl Rollout {
    /// Feeds `lstm` the histories of `record` (teacher forcing): afterwards
    /// the trace holds the network's forward pass on them and `self.record`
    /// is `record`, so that back-propagation follows `∇ log π` of the
    /// recorded actions.
    pub fn replay(&mut self, lstm: &Lstm, record: &Record) {
        let b = record.batch;
        self.table.clear();
        self.trace.start(b, lstm.shape().hidden);
        let tokens = record.tokens(&lstm.shape().tokens);
        for t in 0..record.actions.len() / b.max(1) {
            self.trace.step(lstm, &mut self.table, &tokens[t * b..(t + 1) * b]);
        }
        self.record.clone_from(record);
    }

    /// Runs `lstm` as sensor position `sensor` over `episodes` of `seed`,
    /// the robot being in `state(b, t)` at step `t` of batch episode `b`.
    pub fn run(&mut self, model: &Model, lstm: &Lstm, sensor: usize, seed: u64, episodes: Range<u64>, state: impl Fn(usize, usize) -> usize) {
        self.run_forced(model, lstm, sensor, seed, episodes.map(|e| (e, Vec::new())), state);
    }

    /// [`run`](Self::run) over any episodes of `seed`, each with the actions it must take first
    /// ([`Draws::force`]): batch episode `k` is the `k`-th of `episodes`.
    pub fn run_forced(&mut self, model: &Model, lstm: &Lstm, sensor: usize, seed: u64, episodes: impl IntoIterator<Item = (u64, Vec<ViewAction>)>, state: impl Fn(usize, usize) -> usize) {
        let (indices, forced): (Vec<u64>, Vec<Vec<ViewAction>>) = episodes.into_iter().unzip();
        self.table.clear();
        self.trace.start(indices.len(), lstm.shape().hidden);
        self.draws.start(model, sensor, seed, indices, &mut self.record);
        for (k, f) in forced.into_iter().enumerate() {
            if !f.is_empty() {
                self.draws.force(k, f);
            }
        }
        for t in 0..model.horizon() {
            let probs = self.trace.step(lstm, &mut self.table, self.draws.tokens());
            self.draws.step(model, t, probs, &state, &mut self.record);
        }
    }

    /// Plays episodes of the batch that `source` ran with `lstm` as sensor position `sensor` (by
    /// [`run`](Self::run) or [`replay`](Self::replay), on `seed`) again from a step of their own with
    /// another action there, the robot being in `state(k, t)` at step `t` of branch `k`. Afterwards
    /// `self.record` holds one episode per branch, its steps before [`Branch::at`] copied from
    /// `source`; `self.trace` is not kept.
    ///
    /// Each branch is exactly what [`run_forced`](Self::run_forced) gives that episode with the
    /// source's actions forced before `at` and [`Branch::action`] at it (a test holds the two to the
    /// same records), but the network runs only after `at`, from the state `source`'s trace holds
    /// there, and each step's batch is the branches already past their step: about half the work.
    ///
    /// # Panics
    /// If a branch's `of` or `at` lies outside `source`'s batch or steps.
    #[allow(clippy::too_many_arguments)]
    pub fn run_branches(&mut self, model: &Model, lstm: &Lstm, sensor: usize, seed: u64, source: &Rollout, branches: &[Branch], state: impl Fn(usize, usize) -> usize) {
        let (n, horizon, hd) = (branches.len(), model.horizon(), lstm.shape().hidden);
        let (src, m) = (&source.record, source.record.batch);
        let id = model.sensors()[sensor].id as u64;
        let map = TokenMap::of(model, sensor);
        let record = &mut self.record;
        record.batch = n;
        record.actions.clear();
        record.actions.resize(horizon * n, ViewAction::NW);
        record.observations.clear();
        record.observations.resize(horizon * n, Observation::NULL);
        // Network rows in order of the branch step, so that the rows past theirs are a prefix.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&k| branches[k].at);
        let mut rngs = Vec::with_capacity(n);
        let mut tokens = vec![0u32; n];
        let (mut h, mut c) = (vec![0.0f32; n * hd], vec![0.0f32; n * hd]);
        for (j, &k) in order.iter().enumerate() {
            let Branch { of, episode, at, action } = branches[k];
            assert!(of < m && at < horizon, "branch of batch episode {of} at step {at}: the source has {m} episodes of {horizon} steps");
            // The stream goes through the source's draws up to `at` (each step: the action's draw,
            // then the observation's), so that it goes on from there as in `run_forced`.
            let mut rng = stream(seed, id, episode);
            for t in 0..=at {
                let _: f64 = rng.random();
                let a = if t == at { action } else { src.actions[t * m + of] };
                let o = model.sample_observation(sensor, a, state(k, t), &mut rng);
                debug_assert!(t == at || o == src.observations[t * m + of], "branch {k} departs from its source before its step");
                record.actions[t * n + k] = a;
                record.observations[t * n + k] = o;
            }
            tokens[j] = map.token(action, record.observations[at * n + k]);
            h[j * hd..(j + 1) * hd].copy_from_slice(&source.trace.hidden(at)[of * hd..(of + 1) * hd]);
            c[j * hd..(j + 1) * hd].copy_from_slice(&source.trace.cell_state(at)[of * hd..(of + 1) * hd]);
            rngs.push(rng);
        }
        // Both buffers hold every waiting row's state: a row is written, in alternate buffers, at
        // every step from its first on.
        let (mut h_next, mut c_next) = (h.clone(), c.clone());
        let (mut gates, mut tanh_c, mut probs, mut rows) = (vec![0.0f32; n * 4 * hd], vec![0.0f32; n * hd], vec![0.0f32; n * ACTIONS], vec![0u32; n]);
        self.table.clear();
        for t in 1..horizon {
            let active = order.partition_point(|&k| branches[k].at < t);
            if active == 0 {
                continue;
            }
            let live = active * hd;
            self.table.rows_for(lstm, &tokens[..active], &mut rows[..active]);
            lstm.step(&self.table, &rows[..active], &h[..live], &c[..live], &mut h_next[..live], &mut c_next[..live], &mut gates[..4 * live], &mut tanh_c[..live], &mut probs[..active * ACTIONS]);
            std::mem::swap(&mut h, &mut h_next);
            std::mem::swap(&mut c, &mut c_next);
            for (j, &k) in order[..active].iter().enumerate() {
                let p = &probs[j * ACTIONS..(j + 1) * ACTIONS];
                let a = draw_action(&[p[0] as f64, p[1] as f64, p[2] as f64, p[3] as f64], rngs[j].random());
                let o = model.sample_observation(sensor, a, state(k, t), &mut rngs[j]);
                record.actions[t * n + k] = a;
                record.observations[t * n + k] = o;
                tokens[j] = map.token(a, o);
            }
        }
    }
}

/// An episode of a batch to play again from one of its steps with another action there
/// ([`Rollout::run_branches`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Branch {
    /// The episode's position in the source batch.
    pub of: usize,
    /// Its global index in the seed (its random streams).
    pub episode: u64,
    /// The step it branches at.
    pub at: usize,
    /// The action it takes there.
    pub action: ViewAction,
}

/// The most memory one scorer's filter takes to hold branches beside their sources (`states · lanes`
/// numbers): 256 MiB, which holds a 200×200 site's (81,426 states) 100 episodes and their 300
/// branches of the counterfactual estimator in one filter.
const BRANCH_FILTER_BYTES: usize = 256 << 20;

/// Scores pool episodes: filters each with the pooled sensors' records and `extra` ones, and gives its
/// outcome (and, when asked, the objective before each step).
///
/// The type objective goes through [`BatchFilter`], up to [`LANES`] episodes per pass; the
/// trajectory objective through one [`ForwardFilter`] per episode. Both give every episode exactly the
/// numbers a single filter gives it alone.
pub struct Scorer<'m> {
    model: &'m Model,
    objective: Objective,
    single: ForwardFilter<'m>,
    batch: Option<BatchFilter<'m>>,
    step: Vec<SensorObservation>,
    lane_step: Vec<(usize, SensorObservation)>,
    entropies: Vec<f64>,
    map_types: Vec<usize>,
}

impl<'m> Scorer<'m> {
    /// A scorer of `objective` on `model`.
    pub fn new(model: &'m Model, objective: Objective) -> Self {
        Scorer { model, objective, single: objective.filter(model), batch: None, step: Vec::new(), lane_step: Vec::new(), entropies: Vec::new(), map_types: Vec::new() }
    }

    /// Outcomes of pool episodes `first..first + m`, which `extra`'s records (sensor position, record)
    /// hold as their batch episodes `0..m`. With `before`, also pushes, episode after episode, the
    /// objective of the filter before each step's observations: `0` before step 0 (any constant serves:
    /// it is a baseline, and the batch term cancels it), then after steps `0..t−1`.
    ///
    /// # Panics
    /// If a pooled or extra observation is impossible under the model (they are sampled from it).
    pub fn score(&mut self, pool: &Pool, first: usize, m: usize, extra: &[(usize, &Record)], before: Option<&mut Vec<f64>>) -> Vec<Outcome> {
        let episodes: Vec<usize> = (first..first + m).collect();
        self.score_episodes(pool, &episodes, extra, before)
    }

    /// [`score`](Self::score) of any pool episodes: batch episode `b` of `extra`'s records is pool
    /// episode `episodes[b]`.
    ///
    /// # Panics
    /// As [`score`](Self::score).
    pub fn score_episodes(&mut self, pool: &Pool, episodes: &[usize], extra: &[(usize, &Record)], before: Option<&mut Vec<f64>>) -> Vec<Outcome> {
        self.score_with_branches(pool, episodes, extra, before, &[], &[]).0
    }

    /// [`score_episodes`](Self::score_episodes), and the outcomes of `branches` of those episodes
    /// (branch `j` of batch episode `branches[j].of`, with `own`'s records as its batch episode `j`, which
    /// equal its source's before its step). Each branch is filtered from its step on, from its source's
    /// belief there ([`BatchFilter::fork`]): the numbers of filtering it from step 0, bit for bit, for
    /// the steps before its own.
    ///
    /// # Panics
    /// As [`score`](Self::score); if a branch's source is not a batch episode or its step is past the
    /// horizon.
    pub fn score_with_branches(&mut self, pool: &Pool, episodes: &[usize], extra: &[(usize, &Record)], mut before: Option<&mut Vec<f64>>, branches: &[Branch], own: &[(usize, &Record)]) -> (Vec<Outcome>, Vec<Outcome>) {
        let m = episodes.len();
        let (model, horizon) = (self.model, self.model.horizon());
        assert!(branches.iter().all(|b| b.of < m && b.at < horizon), "a branch outside the batch's {m} episodes of {horizon} steps");
        if self.objective == Objective::Trajectory {
            let scored = (0..m).map(|b| self.score_one(pool, episodes[b], extra, b, before.as_deref_mut())).collect();
            let branched = branches.iter().enumerate().map(|(j, branch)| self.score_one(pool, episodes[branch.of], own, j, None)).collect();
            return (scored, branched);
        }
        // As few passes as LANES allows, their lanes evened out and rounded up to whole vectors.
        let lanes = m.div_ceil(m.div_ceil(LANES).max(1)).max(1).next_multiple_of(4).min(LANES);
        // A pass's branches share its filter: every state's bookkeeping, and the reads of its rows,
        // serve the branches with their sources. As many as fit in BRANCH_FILTER_BYTES (or as many as
        // the pass's own episodes), else in several filters, each filtering the pass's episodes again.
        let fit = (BRANCH_FILTER_BYTES / (model.state_count() * 8).max(1)).max(LANES);
        let mut outcomes = Vec::with_capacity(m);
        let mut branched: Vec<Option<Outcome>> = vec![None; branches.len()];
        let base = before.as_ref().map_or(0, |b| b.len());
        if let Some(before) = before.as_deref_mut() {
            before.resize(base + m * horizon, 0.0);
        }
        for start in (0..m).step_by(lanes) {
            let count = lanes.min(m - start);
            // Lane `count + i` of group `g` is branch `groups[g][i]`, forked at its step: in step order.
            let mut mine: Vec<usize> = (0..branches.len()).filter(|&j| (start..start + count).contains(&branches[j].of)).collect();
            mine.sort_by_key(|&j| branches[j].at);
            let room = fit.saturating_sub(count).max(count).max(1);
            let groups: Vec<&[usize]> = if mine.is_empty() { vec![&mine[..]] } else { mine.chunks(room).collect() };
            for (g, group) in groups.iter().enumerate() {
                let need = (count + group.len()).next_multiple_of(4).max(lanes);
                if self.batch.as_ref().is_none_or(|f| f.lanes() != need) {
                    self.batch = Some(BatchFilter::new(model, need));
                }
                let filter = self.batch.as_mut().expect("made above");
                filter.reset_with(count);
                for t in 0..horizon {
                    while let Some(&j) = group.get(filter.active_lanes() - count).filter(|&&j| branches[j].at == t) {
                        filter.fork(branches[j].of - start);
                    }
                    if t > 0 && g == 0 {
                        if let Some(before) = before.as_deref_mut() {
                            filter.type_entropies_bits(&mut self.entropies);
                            for (k, &h) in self.entropies[..count].iter().enumerate() {
                                before[base + (start + k) * horizon + t] = h;
                            }
                        }
                    }
                    self.lane_step.clear();
                    for k in 0..count {
                        let lane_step = &mut self.lane_step;
                        step_observations(pool, episodes[start + k], extra, start + k, t, |o| lane_step.push((k, o)));
                    }
                    for (i, &j) in group[..filter.active_lanes() - count].iter().enumerate() {
                        let lane_step = &mut self.lane_step;
                        step_observations(pool, episodes[branches[j].of], own, j, t, |o| lane_step.push((count + i, o)));
                    }
                    filter.step(&self.lane_step).unwrap_or_else(|(lane, e)| match lane.checked_sub(count) {
                        None => panic!("episode {}: sampled observations impossible under the model: {e}", episodes[start + lane]),
                        Some(i) => panic!("branch {}: sampled observations impossible under the model: {e}", group[i]),
                    });
                }
                filter.type_entropies_bits(&mut self.entropies);
                filter.map_types(&mut self.map_types);
                let outcome = |lane: usize, e: usize| Outcome { entropy_bits: self.entropies[lane], true_type: model.state_type(pool.state(e, 0)), map_type: self.map_types[lane] };
                if g == 0 {
                    outcomes.extend((0..count).map(|k| outcome(k, episodes[start + k])));
                }
                for (i, &j) in group.iter().enumerate() {
                    branched[j] = Some(outcome(count + i, episodes[branches[j].of]));
                }
            }
        }
        (outcomes, branched.into_iter().map(|o| o.expect("every branch scored")).collect())
    }

    /// Frees the batched filter's beliefs; the next [`score`](Self::score) allocates them again.
    pub fn release_buffers(&mut self) {
        self.batch = None;
    }

    /// Pool episode `e` alone, batch episode `b` of `extra`'s records.
    fn score_one(&mut self, pool: &Pool, e: usize, extra: &[(usize, &Record)], b: usize, mut before: Option<&mut Vec<f64>>) -> Outcome {
        let (model, objective, filter, step) = (self.model, self.objective, &mut self.single, &mut self.step);
        filter.reset();
        for t in 0..model.horizon() {
            if let Some(before) = before.as_deref_mut() {
                before.push(if t == 0 { 0.0 } else { objective.entropy_bits(filter) });
            }
            step.clear();
            step_observations(pool, e, extra, b, t, |o| step.push(o));
            filter.step(step).expect("sampled observations are possible under the model");
        }
        Outcome { entropy_bits: objective.entropy_bits(filter), true_type: model.state_type(pool.state(e, 0)), map_type: filter.map_type() }
    }
}

/// Step `t` of pool episode `e`: the pooled sensors' observations, then those of `extra`'s records (in
/// which `e` is batch episode `b`), in that order.
fn step_observations(pool: &Pool, e: usize, extra: &[(usize, &Record)], b: usize, t: usize, mut push: impl FnMut(SensorObservation)) {
    let (actions, observations) = pool.record(e, t);
    for ((&sensor, &action), &observation) in pool.sensors.iter().zip(actions).zip(observations) {
        push(SensorObservation { sensor, action, observation });
    }
    for &(sensor, r) in extra {
        let i = t * r.batch + b;
        push(SensorObservation { sensor, action: r.actions[i], observation: r.observations[i] });
    }
}

/// Outcomes of every pool episode with `extra` LSTMs acting beside the pooled sensors.
pub fn evaluate_on_pool(model: &Model, objective: Objective, pool: &Pool, extra: &[(usize, &Lstm)]) -> Vec<Outcome> {
    score_pool_chunks(model, objective, pool, |start, episodes| {
        extra
            .iter()
            .map(|&(sensor, lstm)| {
                let mut r = Rollout::default();
                r.run(model, lstm, sensor, pool.seed, episodes.clone(), |b, t| pool.state(start + b, t));
                (sensor, r.record)
            })
            .collect()
    })
}

/// Outcomes of every pool episode with the unsmoothed myopic policy of sensor position `sensor` acting
/// beside the pooled sensors ([`teach_myopic`]'s batched policy, on the sensor's own history), as
/// [`evaluate_on_pool`] scores an LSTM there: the same episodes, so the two pair.
pub fn myopic_on_pool(model: &Model, objective: Objective, pool: &Pool, sensor: usize) -> Vec<Outcome> {
    score_pool_chunks(model, objective, pool, |start, episodes| vec![(sensor, teach_myopic(model, sensor, objective, 0.0, pool.seed, episodes, |b, t| pool.state(start + b, t)))])
}

/// The pool's episodes scored in chunks of [`CHUNK`] in parallel, each beside the records `act(start,
/// episodes)` makes for the chunk's pool episodes `start..` (the seed's episode indices `episodes`):
/// the chunks do not depend on the threads, so neither do the outcomes.
fn score_pool_chunks(model: &Model, objective: Objective, pool: &Pool, act: impl Fn(usize, Range<u64>) -> Vec<(usize, Record)> + Sync) -> Vec<Outcome> {
    let chunks: Vec<Vec<Outcome>> = (0..pool.len().div_ceil(CHUNK))
        .into_par_iter()
        .map_init(|| Scorer::new(model, objective), |scorer, c| {
            let start = c * CHUNK;
            let len = CHUNK.min(pool.len() - start);
            let records = act(start, pool.episode_index(start)..pool.episode_index(start + len));
            let with: Vec<(usize, &Record)> = records.iter().map(|(sensor, r)| (*sensor, r)).collect();
            scorer.score(pool, start, len, &with, None)
        })
        .collect();
    chunks.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::lstm::{FrozenLstm, LstmShape};
    use crate::policy::team::{Participant, PolicyTeam};
    use shared::scenario::builtin;
    use shared::world::World;

    /// Unsmoothed, the team teacher takes in every episode and step a view of least expected `H(Z)`
    /// under the forward filter of its own and the frozen sensor's records (an independent filter),
    /// predicted one step; and it sees what the world loop would show it.
    #[test]
    fn the_team_teacher_takes_the_myopic_view_of_the_team_filter() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let frozen = network(&model, 8, 8, 5);
        let pool = Pool::generate(&model, 11, &[(5, &frozen)], 0, 40);
        let (first, m) = (5, 30);
        let record = teach_on_team_belief(&model, 4, Objective::Type, 0.0, &pool, first, m);
        let myopic = crate::policy::myopic::Myopic::new(&model, 4);
        let nf = model.free_cell_count();
        let mut looked_elsewhere = 0;
        for k in 0..m {
            let mut filter = ForwardFilter::new(&model);
            let mut predicted = model.initial().to_vec();
            for t in 0..model.horizon() {
                let totals: Vec<f64> = predicted.chunks_exact(nf).map(|b| b.iter().sum()).collect();
                let per_view = myopic.expected_per_view(&predicted, &totals);
                let value = |a: ViewAction| per_view[a.index()];
                let least = ViewAction::ALL.iter().map(|&a| value(a)).fold(f64::INFINITY, f64::min);
                let i = t * m + k;
                assert!(value(record.actions[i]) <= least + 1e-9, "episode {k} step {t}: {} against {least}", value(record.actions[i]));
                let (actions, observations) = pool.record(first + k, t);
                let own = SensorObservation { sensor: 4, action: record.actions[i], observation: record.observations[i] };
                filter.step(&[own, SensorObservation { sensor: 5, action: actions[0], observation: observations[0] }]).unwrap();
                predicted.fill(0.0);
                for (s, &b) in filter.state_posterior().iter().enumerate() {
                    let (to, p) = model.transitions(s);
                    for (&t, &p) in to.iter().zip(p) {
                        predicted[t as usize] += b * p;
                    }
                }
                // Its own filter alone would take another view somewhere: the frozen records matter.
                looked_elsewhere += usize::from(record.actions[i] != crate::policy::myopic::Myopic::new(&model, 4).best_view(&own_belief(&model, &record, k, m, t)));
            }
        }
        assert!(looked_elsewhere > 0, "the frozen sensor's records never changed a view");
    }

    /// Unsmoothed, the batched myopic teacher takes in every episode and step a view of least expected
    /// `H(Z)` under a dense `f64` filter of the sensor's own record (an independent computation, predicted
    /// one step), to rounding, and where all four views tie, each about as often; smoothed by 0.2, it
    /// takes another view at about that share of the steps. Over more than one filter's lanes, on the
    /// paper's world and on a building with walls, false alarms and three types.
    #[test]
    fn the_batched_myopic_teacher_takes_the_view_of_least_expected_entropy() {
        let site = crate::generate::building(&crate::generate::BuildingSpec { width: 24, height: 20, sensors: 4, types: 3, horizon: 25, seed: 3 }).unwrap();
        for (model, sensor, m) in [(Model::new(&builtin("paper-stoch-large").unwrap()).unwrap(), 4, LANES + 20), (Model::new(&site).unwrap(), 2, 40)] {
            let robot = Pool::generate(&model, 7, &[], 0, m);
            let myopic = crate::policy::myopic::Myopic::new(&model, sensor);
            let nf = model.free_cell_count();
            // Per record: the steps off a least view, the views taken where all four tie, the detections.
            let walk = |record: &Record| {
                let (mut off, mut where_all_tie, mut detections) = (0, [0usize; ViewAction::COUNT], 0);
                for k in 0..m {
                    let mut predicted = model.initial().to_vec();
                    for t in 0..model.horizon() {
                        let totals: Vec<f64> = predicted.chunks_exact(nf).map(|b| b.iter().sum()).collect();
                        let per_view = myopic.expected_per_view(&predicted, &totals);
                        let least = per_view.iter().copied().fold(f64::INFINITY, f64::min);
                        let most = per_view.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        let i = t * m + k;
                        off += usize::from(per_view[record.actions[i].index()] > least + 2e-12);
                        if most - least < 1e-13 {
                            where_all_tie[record.actions[i].index()] += 1;
                        }
                        detections += usize::from(record.observations[i] != Observation::NULL);
                        crate::policy::myopic::Myopic::fold(&model, &mut predicted, [SensorObservation { sensor, action: record.actions[i], observation: record.observations[i] }]);
                    }
                }
                (off, where_all_tie, detections)
            };
            let episodes = robot.episode_index(0)..robot.episode_index(m);
            let (off, where_all_tie, detections) = walk(&teach_myopic(&model, sensor, Objective::Type, 0.0, robot.seed(), episodes.clone(), |b, t| robot.state(b, t)));
            assert_eq!(off, 0, "every view is a least one");
            assert!(detections > m / 4, "the records hold detections ({detections})");
            let all_tied: usize = where_all_tie.iter().sum();
            assert!(all_tied > 100, "steps where every view ties: {all_tied}");
            for &n in &where_all_tie {
                assert!((n as f64 - all_tied as f64 / 4.0).abs() <= 4.0 * (all_tied as f64 * 3.0 / 16.0).sqrt() + 1.0, "views taken where all tie: {where_all_tie:?}");
            }
            // Smoothed by 0.2, about 0.2 · 3/4 of the steps with one least view take another.
            let (off, _, _) = walk(&teach_myopic(&model, sensor, Objective::Type, 0.2, robot.seed(), episodes, |b, t| robot.state(b, t)));
            let share = off as f64 / (m * model.horizon()) as f64;
            assert!((0.02..0.2).contains(&share), "share of steps off a least view: {share}");
        }
    }

    /// The predicted belief of sensor 4 at step `t` of batch episode `k` from its own records alone.
    fn own_belief(model: &Model, record: &Record, k: usize, m: usize, t: usize) -> Vec<f64> {
        let mut belief = model.initial().to_vec();
        for s in 0..t {
            let i = s * m + k;
            crate::policy::myopic::Myopic::fold(model, &mut belief, [SensorObservation { sensor: 4, action: record.actions[i], observation: record.observations[i] }]);
        }
        belief
    }

    /// A fresh network for model sensor `sensor`.
    fn network(model: &Model, embedding: usize, hidden: usize, sensor: usize) -> Lstm {
        Lstm::init(LstmShape { tokens: TokenMap::of(model, sensor), embedding, hidden }, &mut stream(1, model.sensors()[sensor].id as u64, 0))
    }

    #[test]
    fn pool_and_rollout_match_the_world_loop() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let (a, b) = (network(&model, 16, 8, 2), network(&model, 16, 8, 4));
        let pool = Pool::generate(&model, 9, &[(2, &a)], 10, 300);
        let outcomes = evaluate_on_pool(&model, Objective::Type, &pool, &[(4, &b)]);
        let (fa, fb) = (FrozenLstm::new(a), FrozenLstm::new(b));
        let participants = [Participant { sensor: 2, policy: &fa }, Participant { sensor: 4, policy: &fb }];
        let mut team = crate::policy::team::Recorder { inner: PolicyTeam::new(&participants), actions: Vec::new(), observations: Vec::new() };
        let mut world = World::new(&model, Objective::Type);
        for (e, o) in outcomes.iter().enumerate() {
            let outcome = world.run(&mut team, 9, 10 + e as u64, |_, _| ()).unwrap();
            for t in 0..model.horizon() {
                assert_eq!(pool.state(e, t), world.states()[t]);
                let (acts, obs) = pool.record(e, t);
                assert_eq!((acts[0], obs[0]), (team.actions[t * 2], team.observations[t * 2]));
            }
            assert_eq!(*o, outcome);
        }
    }

    #[test]
    fn a_pool_file_reads_back_equal_and_a_damaged_or_foreign_one_is_refused() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let lstm = network(&model, 8, 8, 2);
        let pool = Pool::generate(&model, 4, &[(2, &lstm)], 3, 50);
        let bytes = pool.to_bytes();
        assert_eq!(Pool::from_bytes(&bytes, &model).unwrap(), pool);
        // Every single-bit flip is caught by the checksum.
        for i in (0..bytes.len()).step_by(97) {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x10;
            assert!(Pool::from_bytes(&damaged, &model).is_err(), "a flip at byte {i} was read");
        }
        assert_eq!(Pool::from_bytes(&bytes[..3], &model).unwrap_err(), "shorter than its checksum");
        let other = Model::new(&builtin("tiny").unwrap()).unwrap();
        let refused = Pool::from_bytes(&bytes, &other).unwrap_err();
        assert!(refused.starts_with("horizon") || refused.contains("sensor position") || refused.contains("state"), "{refused}");
    }

    #[test]
    fn record_tokens_are_what_the_policy_was_fed() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let lstm = network(&model, 8, 8, 3);
        let pool = Pool::generate(&model, 1, &[], 0, 7);
        let mut rollout = Rollout::default();
        rollout.run(&model, &lstm, 3, 1, 0..7, |b, t| pool.state(b, t));
        let tokens = rollout.record.tokens(&lstm.shape().tokens);
        assert_eq!(tokens.len(), 7 * model.horizon());
        for b in 0..7 {
            assert_eq!(tokens[b], START_TOKEN);
            for t in 1..model.horizon() {
                let i = (t - 1) * 7 + b;
                assert_eq!(tokens[t * 7 + b], TokenMap::of(&model, 3).token(rollout.record.actions[i], rollout.record.observations[i]));
            }
        }
        // The trace saw the same rows: its table holds exactly the distinct tokens.
        let mut distinct = tokens.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(rollout.table.len(), distinct.len());
    }

    /// Branches played from their step give exactly the records of the plain path, which plays each
    /// episode from step 0 with the source's actions forced up to the branch step — from a rollout
    /// that acted and from one that replayed a record.
    #[test]
    fn branches_from_their_step_equal_forced_episodes_from_the_start() {
        let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
        let (sensor, m, horizon) = (4, 9, model.horizon());
        let lstm = network(&model, 16, 12, sensor);
        let pool = Pool::generate(&model, 5, &[], 20, m);
        let mut source = Rollout::default();
        source.run(&model, &lstm, sensor, 5, 20..20 + m as u64, |b, t| pool.state(b, t));
        let mut replayed = Rollout::default();
        replayed.replay(&lstm, &source.record);
        let mut branches = Vec::new();
        for of in 0..m {
            for at in [0, of % horizon, horizon - 1, (3 * of + 1) % horizon] {
                let action = ViewAction::ALL[(of + at) % ViewAction::COUNT];
                branches.push(Branch { of, episode: 20 + of as u64, at, action });
            }
        }
        let forced = branches.iter().map(|b| {
            let mut actions: Vec<ViewAction> = (0..b.at).map(|t| source.record.actions[t * m + b.of]).collect();
            actions.push(b.action);
            (b.episode, actions)
        });
        let mut plain = Rollout::default();
        plain.run_forced(&model, &lstm, sensor, 5, forced, |k, t| pool.state(branches[k].of, t));
        for from in [&source, &replayed] {
            let mut fast = Rollout::default();
            fast.run_branches(&model, &lstm, sensor, 5, from, &branches, |k, t| pool.state(branches[k].of, t));
            assert_eq!(fast.record, plain.record);
        }
        // Some branch departs from its source after its step, or the test would not test the network.
        let n = branches.len();
        let departs = branches.iter().enumerate().any(|(k, b)| (b.at + 1..horizon).any(|t| plain.record.actions[t * n + k] != source.record.actions[t * m + b.of]));
        assert!(departs);
    }
}
