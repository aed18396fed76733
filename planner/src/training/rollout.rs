//! Sensors acting in batches of episodes: what one sensor did ([`Record`]), the random streams it
//! draws from ([`Draws`]), and a native LSTM acting, replayed or branched ([`Rollout`]).
//!
//! Batches replay [`shared::world::World::run`]'s draws exactly (the same
//! streams, in the same order per sensor), a batch of episodes in lockstep
//! so that one `sgemm` per step serves the whole batch; a test holds the two
//! to the same numbers.
//!
//! Not for the episodes themselves (`crate::training::episodes`), the teachers imitated
//! (`crate::training::teach`) nor scoring (`crate::training::scorer`).

use std::ops::Range;

use rand::Rng;
use shared::model::Model;
use shared::world::{stream, Stream};
use shared::{Observation, ViewAction};

use crate::policy::draw_action;
use crate::training::lstm::{InputTable, Lstm, TokenMap, Trace, ACTIONS, START_TOKEN};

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
            let p: [f64; ACTIONS] = std::array::from_fn(|a| p[a] as f64);
            let drawn = draw_action(&p, rng.random());
            let action = self.forced.get(k).and_then(|f| f.get(t)).copied().unwrap_or(drawn);
            let o = model.sample_observation(self.sensor, action, state(k, t), rng);
            record.actions.push(action);
            record.observations.push(o);
            self.tokens[k] = map.token(action, o);
        }
    }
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
                let a = draw_action(&std::array::from_fn::<f64, ACTIONS, _>(|a| p[a] as f64), rngs[j].random());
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::episodes::Pool;
    use crate::training::scorer::evaluate_on_pool;
    use crate::training::teach::{teach_myopic, teach_on_team_belief};
    use shared::batch_filter::LANES;
    use shared::filter::{ForwardFilter, SensorObservation};
    use shared::world::Objective;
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
