//! Where a policy gradient starts: a fresh network, or one that imitated a teacher (the myopic or
//! lookahead policy, alone or on the team's belief) by behaviour cloning ([`warm_start`]).
//!
//! Not for the teachers themselves (`crate::training::teach`, `crate::policy`).

use shared::model::Model;
use shared::world::{derive_seed, stream, SeedPurpose};

use crate::policy::myopic::{Lookahead, Myopic};
use crate::policy::{SensingPolicy, Smoothed};
use crate::training::config::{learner, Teacher, TrainConfig, LOOKAHEAD_MAX_STATES};
use crate::training::episodes::{Episodes, Pool};
use crate::training::learner::Direction;
use crate::training::lstm::Lstm;
use crate::training::rollout::Record;
use crate::training::teach::{teach, teach_myopic, teach_on_team_belief};

/// The initial network of `sensor` for a training seeded by `init_seed`.
pub fn initial_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    let id = model.sensors()[sensor].id as u64;
    Lstm::init(config.shape(model, sensor), &mut stream(init_seed, id, 0))
}

/// The network the policy gradient starts from: the initial network, after
/// `config.imitate_myopic` iterations of imitation of the myopic policy
/// when asked for. The imitation's episodes come from `init_seed` too.
pub fn starting_network(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64) -> Lstm {
    warm_start(model, config, sensor, init_seed, false).0
}

/// At most this many points of a warm start's curve besides its first ([`warm_start`]).
pub const WARM_START_CURVE_POINTS: usize = 25;

/// The episodes each point of a warm start's curve is measured on ([`warm_start`]): its standard error
/// about 0.02–0.03 bits on the paper's worlds. The curve's 26 points cost up to a tenth of a site warm
/// start: at 40×40, T 40, 5,200 episodes of one sensor take 0.33 s (uniform policy, one thread), one
/// candidate's plan with its 300-iteration warm start 5.4 s.
pub const WARM_START_CURVE_EPISODES: usize = 200;

/// [`starting_network`], and with `traced` the warm start's curve: `(iteration, bits)`, the objective of
/// the network under imitation acting alone, on one batch of [`WARM_START_CURVE_EPISODES`] fresh episodes (the same
/// batch at every point, so that the curve shows what the imitation changed and not the batches), before
/// the first iteration, every `⌈iterations / WARM_START_CURVE_POINTS⌉` iterations and after the last.
/// Empty without a warm start or without `traced`. Tracing reads the network and changes nothing of it.
pub fn warm_start(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64, traced: bool) -> (Lstm, Vec<(usize, f64)>) {
    let lstm = initial_network(model, config, sensor, init_seed);
    if config.imitate_myopic == 0 {
        return (lstm, Vec::new());
    }
    let batch = traced.then(|| Pool::generate(model, derive_seed(init_seed, SeedPurpose::Imitation, 1), &[], 0, WARM_START_CURVE_EPISODES));
    let objective = |lstm: &Lstm| {
        let outcomes = crate::training::scorer::evaluate_on_pool(model, config.objective, batch.as_ref().expect("traced"), &[(sensor, lstm)]);
        outcomes.iter().map(|o| o.entropy_bits).sum::<f64>() / outcomes.len() as f64
    };
    let trace: Option<&dyn Fn(&Lstm) -> f64> = if traced { Some(&objective) } else { None };
    let m = config.samples;
    let robot = Episodes::new(model, derive_seed(init_seed, SeedPurpose::Imitation, 0), &[], config.imitate_myopic * m, m);
    if matches!(config.teacher, Teacher::Myopic | Teacher::Team) && model.state_count() > LOOKAHEAD_MAX_STATES {
        // On site-scale models the myopic teacher keeps every episode's belief in batched filters, in
        // about a fifth of the time, and draws evenly among tied views (which the per-episode policy
        // breaks by its rounding; its students were worse in BENCHMARKS.md's comparison). Smaller
        // models keep the per-episode policy, and their plans their bits.
        return imitate_records(lstm, config, config.imitate_myopic, trace, |it| {
            let batch = robot.batch(it * m, m);
            let first = batch.first;
            teach_myopic(model, sensor, config.objective, config.imitation_smoothing, batch.seed(), batch.episode_index(first)..batch.episode_index(first + m), |b, t| batch.state(first + b, t))
        });
    }
    // Only the teacher imitated is built.
    let teacher: Box<dyn SensingPolicy> = match config.teacher {
        Teacher::Myopic | Teacher::Team => Box::new(Myopic::for_objective(model, sensor, config.objective)),
        Teacher::Lookahead => Box::new(Lookahead::for_objective(model, sensor, 2, config.objective)),
        Teacher::LookaheadThree => Box::new(Lookahead::for_objective(model, sensor, 3, config.objective)),
    };
    let teacher = Smoothed::new(teacher.as_ref(), config.imitation_smoothing);
    imitate_records(lstm, config, config.imitate_myopic, trace, |it| {
        let batch = robot.batch(it * m, m);
        let first = batch.first;
        teach(model, &teacher, sensor, batch.seed(), batch.episode_index(first)..batch.episode_index(first + m), |b, t| batch.state(first + b, t))
    })
}

/// [`starting_network`] for a candidate beside the frozen sensors of `episodes`: with [`Teacher::Team`] and
/// frozen sensors, the initial network imitates the myopic policy on the team's belief on the first
/// episodes (as many of `config.imitate_myopic` iterations as there are); otherwise
/// [`starting_network`] itself.
pub fn starting_network_beside(model: &Model, config: &TrainConfig, sensor: usize, init_seed: u64, episodes: &Episodes<'_>) -> Lstm {
    if config.teacher != Teacher::Team || config.imitate_myopic == 0 || episodes.sensors().is_empty() {
        return starting_network(model, config, sensor, init_seed);
    }
    let m = config.samples;
    let iterations = config.imitate_myopic.min(episodes.len() / m);
    imitate_records(initial_network(model, config, sensor, init_seed), config, iterations, None, |it| {
        let batch = episodes.batch(it * m, m);
        teach_on_team_belief(model, sensor, config.objective, config.imitation_smoothing, &batch, batch.first, m)
    })
    .0
}

/// Behaviour cloning (maximising the log-likelihood of a teacher's actions) on the teacher's records `record(0)`, `record(1)`, … (one batch of
/// `config.samples` episodes per optimiser step, `iterations` steps); with `trace`, its value of the
/// network at the points [`warm_start`] names.
fn imitate_records(lstm: Lstm, config: &TrainConfig, iterations: usize, trace: Option<&dyn Fn(&Lstm) -> f64>, mut record: impl FnMut(usize) -> Record) -> (Lstm, Vec<(usize, f64)>) {
    let mut learner = learner(lstm, config, config.imitation_learning_rate.unwrap_or(config.learning_rate));
    let stride = iterations.div_ceil(WARM_START_CURVE_POINTS).max(1);
    let mut curve = Vec::new();
    let mut w = None;
    for it in 0..iterations {
        if let Some(trace) = trace.filter(|_| it % stride == 0) {
            curve.push((it, trace(&learner.network())));
        }
        let record = record(it);
        // Descending on −mean log-likelihood per episode; every batch has the same size, so one direction.
        let w = w.get_or_insert_with(|| Direction::sampled(vec![-1.0 / record.batch as f64; record.actions.len()]));
        learner.replay(&record);
        learner.descend(w);
    }
    let lstm = learner.network();
    if let Some(trace) = trace {
        curve.push((iterations, trace(&lstm)));
    }
    (lstm, curve)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::training::config::Estimator;
    use shared::world::Objective;

    /// The warm start's curve reads the network under imitation without changing it, at the points
    /// `warm_start` names: its first is the initial network's objective on the batch, its last the
    /// returned network's.
    #[test]
    fn tracing_the_warm_start_changes_nothing_of_it() {
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        for (imitate_myopic, points) in [(7, (0..7).chain([7]).collect::<Vec<usize>>()), (60, (0..60).step_by(3).chain([60]).collect())] {
            let config = TrainConfig { imitate_myopic, samples: 6, embedding: 8, hidden: 8, imitation_learning_rate: Some(0.05), ..TrainConfig::paper(Objective::Type, Estimator::Stepwise) };
            let (traced, curve) = warm_start(&model, &config, 1, 9, true);
            let (plain, none) = warm_start(&model, &config, 1, 9, false);
            assert!(traced == plain && none.is_empty(), "tracing changed the warm start");
            assert_eq!(curve.iter().map(|p| p.0).collect::<Vec<_>>(), points);
            let batch = Pool::generate(&model, derive_seed(9, SeedPurpose::Imitation, 1), &[], 0, WARM_START_CURVE_EPISODES);
            let objective = |lstm: &Lstm| crate::training::scorer::evaluate_on_pool(&model, Objective::Type, &batch, &[(1, lstm)]).iter().map(|o| o.entropy_bits).sum::<f64>() / WARM_START_CURVE_EPISODES as f64;
            assert_eq!(curve[0].1, objective(&initial_network(&model, &config, 1, 9)));
            assert_eq!(curve.last().unwrap().1, objective(&plain));
            assert!(curve.iter().any(|p| p.1 != curve[0].1), "the imitation moved the network: {curve:?}");
        }
    }
}
