//! The episodes training and scoring share: a [`Pool`] of the robot's trajectories and frozen
//! sensors' records, and the [`Episodes`] a training run draws its batches from.
//!
//! A key design decision made here is the [`Pool`]: the robot's trajectory
//! and the frozen sensors' records in episode `i` do not depend on the
//! candidate under training (see [`shared::world`]), so a greedy round
//! samples them once, for all its `N · M` training episodes, and every
//! candidate of the round trains on the same episodes. Iteration `τ` uses
//! episodes `τM … (τ+1)M − 1`: every iteration still sees fresh samples,
//! exactly as in the paper, but the frozen LSTMs run once per round instead of
//! once per candidate and iteration, and candidates are compared on common
//! random numbers. Episodes too many to hold are sampled a block at a time
//! ([`Episodes`]), each the same as it would be held whole.
//!
//! Not for how a sensor acts in them (`crate::training::rollout`) nor how they are scored
//! (`crate::training::scorer`).

use rayon::prelude::*;
use shared::filter::SensorObservation;
use shared::model::Model;
use shared::world::sample_robot;
use shared::{Observation, ViewAction};

use crate::training::lstm::Lstm;
use crate::training::rollout::{Record, Rollout};

/// Episodes sampled together by one worker.
pub(crate) const CHUNK: usize = 128;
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

    /// Step `t` of pool episode `e`: the pooled sensors' observations, then those of `extra`'s records (in
    /// which `e` is batch episode `b`), in that order.
    pub(crate) fn step_observations(&self, e: usize, extra: &[(usize, &Record)], b: usize, t: usize, mut push: impl FnMut(SensorObservation)) {
        let (actions, observations) = self.record(e, t);
        for ((&sensor, &action), &observation) in self.sensors.iter().zip(actions).zip(observations) {
            push(SensorObservation { sensor, action, observation });
        }
        for &(sensor, r) in extra {
            let i = t * r.batch + b;
            push(SensorObservation { sensor, action: r.actions[i], observation: r.observations[i] });
        }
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
            false => Self::kept_blocks() as f64 * BLOCK_BYTES.max(batch as f64 * per),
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

    /// How many blocks are kept at once: one per worker thread, and one being sampled.
    fn kept_blocks() -> usize {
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
                if recent.len() >= Self::kept_blocks() {
                    recent.pop_front();
                }
                recent.push_back((start, pool.clone()));
            }
            pool
        });
        Batch { pool: BatchPool::Block(pool), first: first - start }
    }
}
