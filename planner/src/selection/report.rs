//! What a plan found, as `plan.json` holds it ([`PlanReport`] and the records of its rounds,
//! refinement and certificate). Not for how a plan is made (`crate::selection::plan`).

use serde::{Deserialize, Serialize};
use shared::world::{Estimate, Evaluation, Objective};

use crate::selection::config::PlanConfig;

/// One refinement step: a selected policy retrained with all the others frozen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineStep {
    /// 1-based pass.
    pub pass: usize,
    /// Sensor id.
    pub sensor: u32,
    /// Joint objective with its policy before the step, on the evaluation episodes, bits.
    pub before_bits: f64,
    /// The same with the retrained policy, bits.
    pub after_bits: f64,
    /// Standard error of `after_bits − before_bits`, paired on the evaluation episodes (0 in plans
    /// written before it was recorded).
    #[serde(default)]
    pub difference_std_error: f64,
    /// Whether the retrained policy was kept: `after_bits − before_bits` is below zero by more than
    /// [`shared::world::CLEAR_STD_ERRORS`] times `difference_std_error`.
    pub accepted: bool,
    /// Mean training estimate over the last 10 % of the step's iterations, bits.
    pub final_training_entropy_bits: f64,
}

/// One candidate's result in one round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateScore {
    /// Sensor id.
    pub sensor: u32,
    /// Joint objective with the frozen sensors, on the round's evaluation episodes, bits.
    pub entropy_bits: f64,
    /// Its standard error.
    pub std_error: f64,
    /// MAP accuracy on the same episodes.
    pub accuracy: f64,
    /// Mean training estimate over the last 10 % of iterations, bits.
    pub final_training_entropy_bits: f64,
    /// Median wall time of one training iteration, ms (not deterministic).
    pub ms_per_iteration: f64,
    /// Whether the warm start (the imitated network) scored better on the round's evaluation episodes
    /// than the policy gradient's result and was kept instead (absent when false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub kept_warm_start: bool,
    /// Policy-gradient iterations it had this round (absent: the full `N`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// Its scores at the cuts of a halving race it passed or left at (absent under the full schedule).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cuts: Vec<CutScore>,
    /// Why it left a halving race before the end (absent for a finalist). A candidate that left is never
    /// chosen: its score is that of a shorter training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dropped: Option<String>,
}

/// A candidate's score at one cut of a halving race, on the round's evaluation episodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CutScore {
    /// Policy-gradient iterations it had at the cut.
    pub iteration: usize,
    /// Joint objective with the frozen sensors, bits.
    pub entropy_bits: f64,
    /// Its standard error.
    pub std_error: f64,
    /// The leader at the cut: the candidate with the lowest objective.
    pub leader: u32,
    /// This candidate's objective minus the leader's, on the same episodes, bits.
    pub minus_leader_bits: f64,
    /// Its paired standard error.
    pub minus_leader_std_error: f64,
}

/// A bound on a candidate's gain in a round: its gain when it was last scored, at the first cut of that
/// round's race (a greedy objective whose gains only shrink as sensors are added makes it an upper bound;
/// the type objective's gains only approximately do).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GainBound {
    /// The round it was scored in.
    pub round: usize,
    /// Policy-gradient iterations it had then.
    pub iteration: usize,
    /// That round's objective before it minus its score, bits.
    pub gain_bits: f64,
}

/// A candidate lazy skipping left out of a round: its bound is below the gain of a candidate already
/// trained to the race's first cut by more than the margin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkippedCandidate {
    /// Sensor id.
    pub sensor: u32,
    /// Its gain when it was last scored.
    pub bound: GainBound,
    /// The candidate with the largest gain at the first cut when it was skipped.
    pub leader: u32,
    /// That gain: the round's objective before it minus the leader's score at the cut, bits.
    pub leader_gain_bits: f64,
    /// The iterations of the cut.
    pub leader_iteration: usize,
}

impl SkippedCandidate {
    /// Why it was skipped, in words, for lazy skipping's `margin_bits`.
    pub fn reason(&self, margin_bits: f64) -> String {
        format!(
            "skipped: its gain in round {} was {:+.4} bits (at {} iterations), below sensor {}'s {:+.4} at the first cut ({} iterations) by more than the margin of {margin_bits} bits",
            self.bound.round, self.bound.gain_bits, self.bound.iteration, self.leader, self.leader_gain_bits, self.leader_iteration
        )
    }
}

/// One greedy round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Round {
    /// 1-based round number.
    pub round: usize,
    /// The sensor selected.
    pub chosen: u32,
    /// Joint objective after adding it, bits: the winning score on the
    /// round's evaluation episodes. Being the smallest of several noisy
    /// scores, it is biased low; see `held_out`.
    pub entropy_bits: f64,
    /// Marginal gain `Δ_i`: the previous round's objective minus this one, bits.
    pub gain_bits: f64,
    /// The selection so far re-evaluated on episodes that chose nothing, so
    /// free of the selection's bias (absent in plans from earlier versions), bits. The file keeps its
    /// mean and standard error as `entropy_bits` and `std_error`; read back, its `samples` is 0.
    #[serde(default, skip_serializing_if = "Option::is_none", with = "entropy_shape")]
    pub held_out: Option<Estimate>,
    /// Every candidate trained this round.
    pub candidates: Vec<CandidateScore>,
    /// The candidates lazy skipping did not train this round (absent when none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped: Vec<SkippedCandidate>,
    /// Under a shortlist, every remaining candidate's screening score, best first (absent when the
    /// round screened none: no shortlist, or no more candidates than it keeps).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub screening: Vec<ScreenScore>,
}

/// A candidate's score in a round's screening ([`PlanConfig::shortlist`]): its untrained myopic policy
/// beside the frozen sensors, on the round's evaluation episodes (those its trained policy is scored
/// on, so the two pair).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScreenScore {
    /// Sensor id.
    pub sensor: u32,
    /// Joint objective with the frozen sensors, bits.
    pub myopic_entropy_bits: f64,
    /// Its standard error.
    pub std_error: f64,
    /// Whether it was among the shortlist's best and so trained this round.
    pub shortlisted: bool,
}

/// How `plan.json` writes a [`Round::held_out`](crate::selection::report::Round::held_out) estimate: `{"entropy_bits": .., "std_error": ..}`.
///
/// The file records no episode count, so an estimate read back has `samples` 0; the episodes it was
/// made on are the plan's held-out episodes, [`PlanConfig::eval_samples`](crate::selection::config::PlanConfig::eval_samples) of them.
mod entropy_shape {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use shared::world::Estimate;

    #[derive(Serialize, Deserialize)]
    struct Shape {
        entropy_bits: f64,
        std_error: f64,
    }

    pub fn serialize<S: Serializer>(value: &Option<Estimate>, s: S) -> Result<S::Ok, S::Error> {
        value.map(|e| Shape { entropy_bits: e.mean, std_error: e.std_error }).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Estimate>, D::Error> {
        Ok(Option::<Shape>::deserialize(d)?.map(|e| Estimate { mean: e.entropy_bits, std_error: e.std_error, samples: 0 }))
    }
}

/// How `plan.json` writes the [`Certificate`](crate::selection::report::Certificate)'s gains and their increases, each a paired difference:
/// `{"bits": .., "std_error": ..}` (and, through `option`, `fidelity.json` one blob's loss).
///
/// The file records no episode count, so a difference read back has `samples` 0; the episodes it was
/// made on are the plan's held-out episodes, [`PlanConfig::eval_samples`](crate::selection::config::PlanConfig::eval_samples) of them.
pub(crate) mod difference_shape {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use shared::world::Estimate;

    #[derive(Serialize, Deserialize)]
    struct Shape {
        bits: f64,
        std_error: f64,
    }

    pub fn serialize<S: Serializer>(values: &[Estimate], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(values.iter().map(|e| Shape { bits: e.mean, std_error: e.std_error }))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Estimate>, D::Error> {
        Ok(Vec::<Shape>::deserialize(d)?.into_iter().map(|e| Estimate { mean: e.bits, std_error: e.std_error, samples: 0 }).collect())
    }

    /// The same shape for one difference.
    pub(crate) mod one {
        use serde::{Deserialize, Deserializer, Serialize, Serializer};
        use shared::world::Estimate;

        use super::Shape;

        pub fn serialize<S: Serializer>(e: &Estimate, s: S) -> Result<S::Ok, S::Error> {
            Shape { bits: e.mean, std_error: e.std_error }.serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Estimate, D::Error> {
            let e = Shape::deserialize(d)?;
            Ok(Estimate { mean: e.bits, std_error: e.std_error, samples: 0 })
        }
    }

    /// The same shape for one difference that may be absent.
    pub(crate) mod option {
        use serde::{Deserialize, Deserializer, Serialize, Serializer};
        use shared::world::Estimate;

        use super::Shape;

        pub fn serialize<S: Serializer>(value: &Option<Estimate>, s: S) -> Result<S::Ok, S::Error> {
            value.map(|e| Shape { bits: e.mean, std_error: e.std_error }).serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Estimate>, D::Error> {
            Ok(Option::<Shape>::deserialize(d)?.map(|e| Estimate { mean: e.bits, std_error: e.std_error, samples: 0 }))
        }
    }
}

/// What sharpening tried and kept (`plan.json`'s `sharpening`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sharpening {
    /// The factor kept: 1 when none was clearly better.
    pub factor: f32,
    /// Each factor tried, with the team's objective sharpened by it minus as trained, paired on 20,000
    /// episodes of `SeedPurpose::Sharpening`, bits.
    #[serde(with = "sharpening_tried_shape")]
    pub tried: Vec<(f32, Estimate)>,
}

/// `tried` as `[{"factor", "bits", "std_error"}]`.
mod sharpening_tried_shape {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};
    use shared::world::Estimate;

    #[derive(Serialize, Deserialize)]
    struct Shape {
        factor: f32,
        bits: f64,
        std_error: f64,
    }

    pub fn serialize<S: Serializer>(values: &[(f32, Estimate)], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(values.iter().map(|(factor, e)| Shape { factor: *factor, bits: e.mean, std_error: e.std_error }))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<(f32, Estimate)>, D::Error> {
        Ok(Vec::<Shape>::deserialize(d)?.into_iter().map(|e| (e.factor, Estimate { mean: e.bits, std_error: e.std_error, samples: 0 })).collect())
    }
}

/// The check of Prop. 1 and Theorem 1 on the estimated gains.
///
/// The gains are those of the held-out re-evaluations: every round's selection
/// so far on one common set of episodes that chose nothing, so consecutive
/// gains are paired differences and free of the selection's bias.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Certificate {
    /// Prop. 1: `Δ_{i+1} ≤ Δ_i` for every round, on the point estimates.
    pub gains_non_increasing: bool,
    /// `(k + 1) / k`.
    pub ratio_bound: f64,
    /// `Δ_i / Δ_{i+1}` for `i = 1 … k−1`, on the point estimates; `None` (`null`) where `Δ_{i+1}` is not
    /// positive, as when a later sensor adds nothing measurable, and the ratio is undefined.
    pub ratios: Vec<Option<f64>>,
    /// Whether every gain is positive and every ratio within the bound, on the point estimates.
    pub holds: bool,
    /// What holding means for this objective.
    pub statement: String,
    /// The held-out gains `Δ_i` with paired standard errors, bits (absent in plans from earlier versions).
    /// The file keeps each one's mean and standard error as `bits` and `std_error`; read back, its
    /// `samples` is 0, as for [`gain_increases`](Self::gain_increases).
    #[serde(default, skip_serializing_if = "Vec::is_empty", with = "difference_shape")]
    pub held_out_gains: Vec<Estimate>,
    /// `Δ_{i+1} − Δ_i` with paired standard errors: Prop. 1 is violated beyond noise where one is more
    /// than two standard errors above zero.
    #[serde(default, skip_serializing_if = "Vec::is_empty", with = "difference_shape")]
    pub gain_increases: Vec<Estimate>,
    /// Prop. 1 on the held-out gains: `violated` (some gain increases by more than two paired standard
    /// errors), `inconclusive` (some increases, but within two standard errors) or `holds` (none increases).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub non_increasing_verdict: String,
}

/// Two certificates are equal when `plan.json` records them alike: the episode count of each gain,
/// which the file does not keep, is left out, so that a certificate read back equals the one written.
impl PartialEq for Certificate {
    fn eq(&self, other: &Certificate) -> bool {
        let Certificate { gains_non_increasing, ratio_bound, ratios, holds, statement, held_out_gains, gain_increases, non_increasing_verdict } = self;
        let recorded = |a: &[Estimate], b: &[Estimate]| a.len() == b.len() && a.iter().zip(b).all(|(a, b)| (a.mean, a.std_error) == (b.mean, b.std_error));
        *gains_non_increasing == other.gains_non_increasing
            && *ratio_bound == other.ratio_bound
            && *ratios == other.ratios
            && *holds == other.holds
            && *statement == other.statement
            && recorded(held_out_gains, &other.held_out_gains)
            && recorded(gain_increases, &other.gain_increases)
            && *non_increasing_verdict == other.non_increasing_verdict
    }
}

/// `plan.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanReport {
    /// Format tag, `imas2-plan/1`.
    pub format: String,
    /// Scenario name.
    pub scenario: String,
    /// Scenario fingerprint, hex.
    pub scenario_fingerprint: String,
    /// Candidate sensor ids.
    pub candidates: Vec<u32>,
    /// Sensors selected.
    pub k: usize,
    /// Objective.
    pub objective: Objective,
    /// All settings.
    pub config: PlanConfig,
    /// Selected sensor ids, in selection order.
    pub selected: Vec<u32>,
    /// Where the selected sensors go in the scenario's map frame, in selection order.
    #[serde(default)]
    pub placements: Vec<crate::deployment::placement::Placement>,
    /// Objective with no sensor (`H(Z)` exactly for the type; estimated for the trajectory), bits.
    pub prior_entropy_bits: f64,
    /// Every round.
    pub rounds: Vec<Round>,
    /// Every refinement step, in order (absent when none was asked for).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub refinement: Vec<RefineStep>,
    /// Whether the selected policies were sharpened after the rounds and the refinement, and how
    /// (absent on objectives that are not sharpened).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sharpening: Option<Sharpening>,
    /// Prop. 1 / Theorem 1 check.
    pub certificate: Certificate,
    /// The selected policies on fresh episodes.
    pub evaluation: Evaluation,
    /// The same sensors' best static assignment, uniform, cycle, myopic, lookahead (small models) and trained policies on the
    /// final evaluation's episodes, with paired differences (absent in plans from earlier versions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub comparison: Option<crate::policy::untrained::StaticReport>,
    /// Selected policies' weights, relative to the plan directory.
    pub policies: Vec<PolicyFile>,
    /// Median ms per training iteration over all candidates (the only
    /// fields, with `wall_seconds`, that differ between identical runs).
    pub ms_per_iteration: f64,
    /// Wall time of this invocation, s.
    pub wall_seconds: f64,
}

impl PlanReport {
    /// Policy-gradient iterations of every candidate of every round and of every refinement step
    /// (imitation excluded).
    pub fn policy_gradient_iterations(&self) -> usize {
        let n = self.config.train.iterations;
        self.rounds.iter().flat_map(|r| &r.candidates).map(|c| c.iterations.unwrap_or(n)).sum::<usize>() + self.refinement.len() * n
    }

    /// Iterations of imitation of the myopic policy before the policy gradient: once per candidate, whose
    /// starting network serves every round.
    pub fn imitation_iterations(&self) -> usize {
        self.config.candidates.len() * self.config.train.imitate_myopic
    }

    /// Sum over candidates of the median time per policy-gradient iteration times its iterations, s
    /// (not deterministic).
    pub fn training_seconds(&self) -> f64 {
        let n = self.config.train.iterations;
        self.rounds.iter().flat_map(|r| &r.candidates).map(|c| c.ms_per_iteration * c.iterations.unwrap_or(n) as f64 / 1e3).sum()
    }
}

/// Where a selected policy is stored (its path relative to the plan directory).
pub type PolicyFile = shared::run::PolicyEntry;

#[cfg(test)]
mod tests {
    use super::*;

    /// Estimates keep the shapes plan.json has always had, and read back as written but for the count.
    #[test]
    fn estimates_keep_their_shapes_in_the_file() {
        let e = Estimate { mean: 0.25, std_error: 0.5, samples: 7 };
        let round = Round { round: 1, chosen: 2, entropy_bits: 1.0, gain_bits: 0.5, held_out: Some(e), candidates: Vec::new(), skipped: Vec::new(), screening: Vec::new() };
        let json = serde_json::to_string(&round).unwrap();
        assert!(json.contains(r#""held_out":{"entropy_bits":0.25,"std_error":0.5}"#), "{json}");
        assert_eq!(serde_json::from_str::<Round>(&json).unwrap().held_out, Some(Estimate { samples: 0, ..e }));
        let certificate = Certificate { gains_non_increasing: true, ratio_bound: 1.5, ratios: Vec::new(), holds: true, statement: String::new(), held_out_gains: vec![e], gain_increases: vec![e, e], non_increasing_verdict: "holds".into() };
        let json = serde_json::to_string(&certificate).unwrap();
        assert!(json.contains(r#""held_out_gains":[{"bits":0.25,"std_error":0.5}],"gain_increases":[{"bits":0.25,"std_error":0.5},{"bits":0.25,"std_error":0.5}]"#), "{json}");
        let read: Certificate = serde_json::from_str(&json).unwrap();
        assert_eq!((read.held_out_gains[0].samples, &read), (0, &certificate));
    }
}
