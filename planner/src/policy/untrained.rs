//! Baselines that need no training, which a learned policy must beat on the
//! same sensors: the best static assignment (each sensor one fixed view, the
//! cycle or uniform, found by coordinate descent), the myopic and lookahead policies, and for scale
//! the pooled reference of [`crate::policy::pooled`], which no decentralised policy is expected to reach, and
//! the every-view bound of [`crate::policy::bound`], which no policy of the set can go below.
//!
//! A key design decision made here is that the search and the comparison
//! use different episodes: the assignment is chosen on one set of episodes
//! (common random numbers across every candidate assignment, so the search
//! compares like with like), then every policy is re-scored on fresh
//! episodes, where the best static assignment is not favoured by having been
//! picked there, and the differences are paired per episode.

use serde::{Deserialize, Serialize};
use shared::filter::FilterError;
use shared::model::Model;
use shared::world::{derive_seed, Estimate, Evaluation, Objective, Outcome, Score, SeedPurpose};
use shared::ViewAction;

use crate::policy::names;
use crate::policy::bound::{every_view_outcomes, EVERY_VIEW};
use crate::evaluation::outcomes_reporting;
use crate::policy::myopic::{Lookahead, Myopic};
use crate::policy::{SensingPolicy, SimplePolicy};
use crate::policy::pooled::{pooled_outcomes, PooledPolicy};
use crate::progress::{Progress, Quiet};
use crate::policy::team::Participant;

/// The static policies a sensor may be assigned, in the order they are tried.
pub const STATIC_OPTIONS: [SimplePolicy; 6] = [
    SimplePolicy::Fixed(ViewAction::NW),
    SimplePolicy::Fixed(ViewAction::NE),
    SimplePolicy::Fixed(ViewAction::SW),
    SimplePolicy::Fixed(ViewAction::SE),
    SimplePolicy::Cycle,
    SimplePolicy::Uniform,
];

/// Most coordinate-descent passes before the search stops anyway.
pub const MAX_PASSES: usize = 20;

/// The rows every comparison has, before the caller's: their order and labels are these, and every
/// reader of a comparison finds a row by them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UntrainedRow {
    /// `best static`: the best static assignment, found on episodes of its own ([`best_static`]).
    BestStatic,
    /// `uniform`.
    Uniform,
    /// `cycle`.
    Cycle,
    /// `myopic`, for the comparison's objective.
    Myopic,
    /// `lookahead` (two steps), for the comparison's objective.
    Lookahead,
    /// The pooled reference, [`POOLED_REFERENCE`]: labelled `pooled:` and the policy it pools.
    Pooled,
    /// The every-view bound, [`EVERY_VIEW`].
    EveryView,
}

impl UntrainedRow {
    /// Every row, in the comparison's order: [`index`](Self::index) is a row's position among
    /// [`StaticReport::rows`].
    pub const ALL: [UntrainedRow; 7] = [UntrainedRow::BestStatic, UntrainedRow::Uniform, UntrainedRow::Cycle, UntrainedRow::Myopic, UntrainedRow::Lookahead, UntrainedRow::Pooled, UntrainedRow::EveryView];

    /// Its label, the [`Row::policy`] a comparison writes.
    pub fn label(self) -> String {
        match self {
            UntrainedRow::BestStatic => BEST_STATIC.into(),
            UntrainedRow::Uniform => names::UNIFORM.into(),
            UntrainedRow::Cycle => names::CYCLE.into(),
            UntrainedRow::Myopic => names::MYOPIC.into(),
            UntrainedRow::Lookahead => Lookahead::name(2),
            UntrainedRow::Pooled => POOLED_REFERENCE.to_string(),
            UntrainedRow::EveryView => EVERY_VIEW.into(),
        }
    }

    /// Its position among a comparison's rows, as [`static_baseline`] writes them.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The row `policy` labels, if it is one of these: any `pooled:` label is the pooled reference, so
    /// that a comparison that pooled another policy reads as one.
    pub fn of(policy: &str) -> Option<UntrainedRow> {
        if policy.starts_with(PooledPolicy::PREFIX) {
            return Some(UntrainedRow::Pooled);
        }
        UntrainedRow::ALL.into_iter().find(|r| *r != UntrainedRow::Pooled && r.label() == policy)
    }
}

/// [`UntrainedRow::BestStatic`]'s label.
const BEST_STATIC: &str = "best static";

/// One policy of the set on the fresh episodes, against the best static assignment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The label of an [`UntrainedRow`] or what the caller adds.
    pub policy: String,
    /// Its score.
    #[serde(flatten)]
    pub score: Score,
    /// Its entropy minus the best static assignment's, per episode, averaged, bits.
    pub minus_static_bits: f64,
    /// Standard error of that paired difference.
    pub minus_static_std_error: f64,
    /// Its entropy minus the myopic policy's, per episode, averaged, bits.
    pub minus_myopic_bits: f64,
    /// Standard error of that paired difference.
    pub minus_myopic_std_error: f64,
    /// Its entropy minus the first of the caller's policies' (a plan's trained ones), when there are any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minus_trained_bits: Option<f64>,
    /// Standard error of that paired difference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minus_trained_std_error: Option<f64>,
}

impl Row {
    /// Which of the comparison's own rows it is (`None`: one the caller added).
    pub fn untrained(&self) -> Option<UntrainedRow> {
        UntrainedRow::of(&self.policy)
    }
}

/// `imas2 baseline static`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StaticReport {
    /// Scenario name.
    pub scenario: String,
    /// Sensor ids, in the order given.
    pub sensors: Vec<u32>,
    /// What is minimised.
    pub objective: Objective,
    /// Each sensor's static policy, in `sensors` order.
    pub assignment: Vec<String>,
    /// Coordinate-descent passes (the last changes nothing, unless the search hit its cap).
    pub passes: usize,
    /// Episodes of the search.
    pub search_samples: usize,
    /// The assignment's entropy on the search episodes (biased low: it was picked there), bits.
    pub search_entropy_bits: f64,
    /// Episodes of the comparison.
    pub eval_samples: usize,
    /// The user's seed; search and comparison episodes derive from it.
    pub seed: u64,
    /// Best static, uniform, cycle, myopic, lookahead, the pooled reference, the every-view bound and
    /// any other policies asked for, on the fresh episodes.
    pub rows: Vec<Row>,
}

fn score_of(model: &Model, policies: &[Box<dyn SensingPolicy + '_>], sensors: &[usize], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>, FilterError> {
    score_reporting(model, "", policies, sensors, objective, samples, seed, &Quiet)
}

/// [`score_of`] as one phase of `progress`, labelled `name`, advancing by one per episode.
#[allow(clippy::too_many_arguments)]
fn score_reporting(model: &Model, name: &str, policies: &[Box<dyn SensingPolicy + '_>], sensors: &[usize], objective: Objective, samples: usize, seed: u64, progress: &dyn Progress) -> Result<Vec<Outcome>, FilterError> {
    let participants: Vec<Participant<'_>> = sensors.iter().zip(policies).map(|(&sensor, p)| Participant { sensor, policy: p.as_ref() }).collect();
    outcomes_reporting(model, &participants, objective, samples, seed, name, progress)
}

/// Episodes `0..samples` of `seed` with model sensors `sensors` running `assignment` (one simple policy
/// each, as a static report's `assignment` names them): the episodes every other team of `seed` sees.
///
/// # Errors
/// The filter's, for an observation a view cannot make.
///
/// # Panics
/// If `assignment` and `sensors` differ in length.
pub fn simple_outcomes(model: &Model, sensors: &[usize], assignment: &[SimplePolicy], objective: Objective, samples: usize, seed: u64) -> Result<Vec<Outcome>, FilterError> {
    assert_eq!(sensors.len(), assignment.len(), "one policy per sensor");
    let policies: Vec<Box<dyn SensingPolicy>> = assignment.iter().map(|p| p.build()).collect();
    score_of(model, &policies, sensors, objective, samples, seed)
}

fn mean(outcomes: &[Outcome]) -> f64 {
    Estimate::of(outcomes.iter().map(|o| o.entropy_bits)).mean
}

/// The best static assignment of model sensors `sensors` by coordinate
/// descent from all-uniform: sensor by sensor, each option of
/// [`STATIC_OPTIONS`] with the others held, a strictly lower entropy on the
/// search episodes kept; passes until one changes nothing. Returns the
/// assignment, the passes and its search entropy.
///
/// Each pass is a phase of `progress`, one unit per sensor and option.
pub fn best_static(model: &Model, sensors: &[usize], objective: Objective, samples: usize, seed: u64, progress: &dyn Progress) -> Result<(Vec<SimplePolicy>, usize, f64), FilterError> {
    let search_seed = derive_seed(seed, SeedPurpose::Eval, 0);
    let value = |choice: &[SimplePolicy]| -> Result<f64, FilterError> {
        let policies: Vec<Box<dyn SensingPolicy>> = choice.iter().map(|p| p.build()).collect();
        let v = mean(&score_of(model, &policies, sensors, objective, samples, search_seed)?);
        progress.advance(1);
        Ok(v)
    };
    // A unit per sensor and option; the option a sensor holds is not scored again, and counts as done.
    let trials_per_pass = sensors.len() * STATIC_OPTIONS.len();
    progress.start(1 + trials_per_pass as u64, &format!("best static assignment: pass 1, {samples} episodes per assignment"));
    let mut choice = vec![SimplePolicy::Uniform; sensors.len()];
    let mut current = value(&choice)?;
    let mut passes = 0;
    while passes < MAX_PASSES {
        passes += 1;
        if passes > 1 {
            progress.finish();
            progress.start(trials_per_pass as u64, &format!("best static assignment: pass {passes}, {samples} episodes per assignment"));
        }
        let mut changed = false;
        for k in 0..sensors.len() {
            for option in STATIC_OPTIONS {
                if option == choice[k] {
                    progress.advance(1);
                    continue;
                }
                let mut trial = choice.clone();
                trial[k] = option;
                let v = value(&trial)?;
                if v < current {
                    (choice, current, changed) = (trial, v, true);
                }
            }
        }
        if !changed {
            break;
        }
    }
    progress.finish();
    Ok((choice, passes, current))
}

/// The pooled reference of a comparison ([`crate::policy::pooled`]): the two-step lookahead policy, the
/// comparison's strongest decentralised rule, on the pooled belief.
pub const POOLED_REFERENCE: PooledPolicy = PooledPolicy::Lookahead(2);

/// The best static assignment of `sensors` (ids), then every [`UntrainedRow`] in order: it, uniform,
/// cycle, myopic, lookahead, the pooled reference ([`POOLED_REFERENCE`]: not a decentralised policy, a
/// mark of what sharing every record would give), the every-view bound ([`crate::policy::bound`]: a
/// floor under every policy of the set), and every one of `others` (a name and one policy per sensor, e.g. a
/// plan's trained LSTMs) on `eval_samples` fresh episodes with paired
/// differences.
#[allow(clippy::too_many_arguments)]
pub fn static_baseline<'m>(
    model: &'m Model,
    scenario: &str,
    ids: &[u32],
    objective: Objective,
    samples: usize,
    eval_samples: usize,
    seed: u64,
    others: Vec<(String, Vec<Box<dyn SensingPolicy + 'm>>)>,
    progress: &dyn Progress,
) -> anyhow::Result<StaticReport> {
    let sensors: Vec<usize> = ids.iter().map(|&id| model.sensor_index(id).ok_or_else(|| anyhow::anyhow!("--sensors: the scenario has no sensor {id}"))).collect::<anyhow::Result<_>>()?;
    if sensors.is_empty() {
        anyhow::bail!("--sensors: give at least one sensor");
    }
    let (assignment, passes, search_entropy_bits) = best_static(model, &sensors, objective, samples, seed, progress)?;
    let fresh = derive_seed(seed, SeedPurpose::Final, 0);
    let mut scored = Vec::new();
    for row in UntrainedRow::ALL {
        let name = row.label();
        let team = |policies: Vec<Box<dyn SensingPolicy + '_>>| score_reporting(model, &name, &policies, &sensors, objective, eval_samples, fresh, progress);
        let o = match row {
            UntrainedRow::BestStatic => team(assignment.iter().map(|p| p.build()).collect())?,
            UntrainedRow::Uniform => team(sensors.iter().map(|_| SimplePolicy::Uniform.build()).collect())?,
            UntrainedRow::Cycle => team(sensors.iter().map(|_| SimplePolicy::Cycle.build()).collect())?,
            UntrainedRow::Myopic => team(sensors.iter().map(|&s| Box::new(Myopic::for_objective(model, s, objective)) as Box<dyn SensingPolicy>).collect())?,
            UntrainedRow::Lookahead => team(sensors.iter().map(|&s| Box::new(Lookahead::for_objective(model, s, 2, objective)) as Box<dyn SensingPolicy>).collect())?,
            UntrainedRow::Pooled => {
                progress.start(eval_samples as u64, &format!("{name}: {eval_samples} episodes"));
                let o = pooled_outcomes(model, &sensors, POOLED_REFERENCE, objective, eval_samples, fresh, progress)?;
                progress.finish();
                o
            }
            UntrainedRow::EveryView => every_view_outcomes(model, &sensors, objective, eval_samples, fresh, progress)?,
        };
        scored.push((name, o));
    }
    let first_other = scored.len();
    for (name, policies) in others {
        let o = score_reporting(model, &name, &policies, &sensors, objective, eval_samples, fresh, progress)?;
        scored.push((name, o));
    }
    let (best, myopic) = (Outcome::entropies(&scored[UntrainedRow::BestStatic.index()].1), Outcome::entropies(&scored[UntrainedRow::Myopic.index()].1));
    let trained = scored.get(first_other).map(|s| Outcome::entropies(&s.1));
    let rows = scored
        .into_iter()
        .map(|(name, o)| {
            let h = Outcome::entropies(&o);
            let (s, m) = (Estimate::paired_difference(&h, &best), Estimate::paired_difference(&h, &myopic));
            let t = trained.as_ref().map(|t| Estimate::paired_difference(&h, t));
            Row {
                policy: name,
                score: (&Evaluation::from_outcomes(model, objective, &o)).into(),
                minus_static_bits: s.mean,
                minus_static_std_error: s.std_error,
                minus_myopic_bits: m.mean,
                minus_myopic_std_error: m.std_error,
                minus_trained_bits: t.map(|t| t.mean),
                minus_trained_std_error: t.map(|t| t.std_error),
            }
        })
        .collect();
    Ok(StaticReport {
        scenario: scenario.into(),
        sensors: ids.to_vec(),
        objective,
        assignment: assignment.iter().map(|p| p.to_string()).collect(),
        passes,
        search_samples: samples,
        search_entropy_bits,
        eval_samples,
        seed,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::scenario::builtin;

    /// No single change of one sensor's static policy improves the result on
    /// the search episodes, and the result is no worse than all-uniform.
    #[test]
    fn the_assignment_is_a_coordinate_minimum() {
        let model = Model::new(&builtin("paper-stoch-small").unwrap()).unwrap();
        let sensors = [2, 4, 6];
        let (choice, passes, h) = best_static(&model, &sensors, Objective::Type, 300, 5, &Quiet).unwrap();
        assert!(passes < MAX_PASSES);
        let seed = derive_seed(5, SeedPurpose::Eval, 0);
        let value = |c: &[SimplePolicy]| mean(&score_of(&model, &c.iter().map(|p| p.build()).collect::<Vec<_>>(), &sensors, Objective::Type, 300, seed).unwrap());
        assert_eq!(value(&choice), h);
        assert!(h < value(&[SimplePolicy::Uniform; 3]));
        for k in 0..3 {
            for option in STATIC_OPTIONS {
                let mut trial = choice.clone();
                trial[k] = option;
                assert!(value(&trial) >= h, "sensor {k}: {option} improves on {choice:?}");
            }
        }
    }

    /// Each row's label reads back as that row, at its index; a label the caller adds is none of them.
    #[test]
    fn the_rows_labels_read_back_in_order() {
        for (i, row) in UntrainedRow::ALL.into_iter().enumerate() {
            assert_eq!((UntrainedRow::of(&row.label()), row.index()), (Some(row), i));
        }
        assert_eq!(UntrainedRow::of("pooled:myopic"), Some(UntrainedRow::Pooled));
        assert_eq!(UntrainedRow::of("trained"), None);
    }

    /// Phases as [`Progress`] receives them: label, total, units advanced.
    #[derive(Default)]
    struct Recorder(std::sync::Mutex<Vec<(String, u64, u64)>>);

    impl Progress for Recorder {
        fn start(&self, total: u64, message: &str) {
            self.0.lock().unwrap().push((message.to_string(), total, 0));
        }
        fn set_message(&self, _: &str) {}
        fn advance(&self, units: u64) {
            self.0.lock().unwrap().last_mut().expect("a phase started").2 += units;
        }
        fn finish(&self) {}
        fn note(&self, _: &str) {}
    }

    /// The comparison reports each pass of the search and each row's evaluation as a phase, and each
    /// phase advances exactly to its total (so a bar ends full and its ETA is right).
    #[test]
    fn the_comparison_reports_every_phase_to_its_end() {
        let model = Model::new(&builtin("paper-det-small").unwrap()).unwrap();
        let recorder = Recorder::default();
        let report = static_baseline(&model, "paper-det-small", &[4, 6], Objective::Type, 40, 60, 3, Vec::new(), &recorder).unwrap();
        let phases = recorder.0.into_inner().unwrap();
        let passes: Vec<_> = phases.iter().filter(|p| p.0.starts_with("best static assignment: pass")).collect();
        assert_eq!(passes.len(), report.passes, "{phases:?}");
        for row in &report.rows {
            assert!(phases.iter().any(|p| p.0 == format!("{}: 60 episodes", row.policy)), "no phase for {}: {phases:?}", row.policy);
        }
        for (label, total, advanced) in &phases {
            assert_eq!(advanced, total, "{label}");
        }
    }

    /// A site-scale model's comparison has the same rows as a paper world's: the lookahead policy, the
    /// pooled lookahead reference and the every-view bound beside the rest, and the lookahead and
    /// bound rows are their own evaluations on the comparison's episodes.
    #[test]
    fn a_site_comparison_has_the_lookahead_rows() {
        let site = crate::generate::building(&crate::generate::BuildingSpec { width: 24, height: 20, sensors: 4, types: 3, horizon: 12, seed: 3 }).unwrap();
        let model = Model::new(&site).unwrap();
        assert!(model.state_count() > crate::training::config::LOOKAHEAD_MAX_STATES, "{} states", model.state_count());
        let ids: Vec<u32> = site.sensors.iter().take(2).map(|s| s.id).collect();
        let report = static_baseline(&model, &site.name, &ids, Objective::Type, 20, 30, 4, Vec::new(), &Quiet).unwrap();
        let names: Vec<&str> = report.rows.iter().map(|r| r.policy.as_str()).collect();
        assert_eq!(names, ["best static", "uniform", "cycle", "myopic", "lookahead", "pooled:lookahead", "every-view"]);
        let sensors: Vec<usize> = ids.iter().map(|&id| model.sensor_index(id).unwrap()).collect();
        let lookahead: Vec<Box<dyn SensingPolicy>> = sensors.iter().map(|&s| Box::new(Lookahead::new(&model, s)) as Box<dyn SensingPolicy>).collect();
        let alone = score_of(&model, &lookahead, &sensors, Objective::Type, 30, derive_seed(4, SeedPurpose::Final, 0)).unwrap();
        assert_eq!(report.rows[4].score.entropy_bits, Evaluation::from_outcomes(&model, Objective::Type, &alone).entropy_bits);
        let bound = every_view_outcomes(&model, &sensors, Objective::Type, 30, derive_seed(4, SeedPurpose::Final, 0), &Quiet).unwrap();
        assert_eq!(report.rows[6].score.entropy_bits, Evaluation::from_outcomes(&model, Objective::Type, &bound).entropy_bits);
    }

    /// For the trajectory objective every row of the comparison is that objective's: the myopic,
    /// lookahead and pooled rows are the trajectory objective's policies (not the type's, which on
    /// tiny's sensor 2 choose other views), each scored on `H(X_e | y)` on the comparison's episodes.
    #[test]
    fn a_trajectory_comparison_is_the_trajectory_objectives() {
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        let report = static_baseline(&model, "tiny", &[2], Objective::Trajectory, 50, 400, 5, Vec::new(), &Quiet).unwrap();
        assert_eq!(report.objective, Objective::Trajectory);
        let fresh = derive_seed(5, SeedPurpose::Final, 0);
        let entropy = |policy: Box<dyn SensingPolicy + '_>| Evaluation::from_outcomes(&model, Objective::Trajectory, &score_of(&model, &[policy], &[2], Objective::Trajectory, 400, fresh).unwrap()).entropy_bits;
        let (myopic, lookahead) = (entropy(Box::new(Myopic::for_objective(&model, 2, Objective::Trajectory))), entropy(Box::new(Lookahead::for_objective(&model, 2, 2, Objective::Trajectory))));
        assert_eq!(report.rows[3].score.entropy_bits, myopic);
        assert_eq!(report.rows[4].score.entropy_bits, lookahead);
        assert_ne!(myopic, entropy(Box::new(Myopic::new(&model, 2))), "the type's myopic policy looks elsewhere");
        assert_ne!(lookahead, entropy(Box::new(Lookahead::new(&model, 2))), "the type's lookahead policy looks elsewhere");
        let pooled = pooled_outcomes(&model, &[2], POOLED_REFERENCE, Objective::Trajectory, 400, fresh, &Quiet).unwrap();
        assert_eq!(report.rows[5].score.entropy_bits, Evaluation::from_outcomes(&model, Objective::Trajectory, &pooled).entropy_bits);
        assert_eq!(report.rows[5].score.entropy_bits, lookahead, "a pooled team of one is its own lookahead policy");
    }
}
