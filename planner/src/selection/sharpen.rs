//! Sharpening the selected policies after the rounds and the refinement: every selected LSTM's action
//! logits multiplied by one factor ([`Lstm::sharpened`]), kept when the team is clearly better so.
//!
//! A key design decision is to sharpen only on the trajectory objective. There the policies imitate a
//! near-deterministic teacher (the two-step lookahead policy) and the draws of their softer
//! distributions cost the team: on the four paper worlds at 5 of 9 every default plan kept factor 8,
//! 0.0012–0.0095 bits better than as trained on the sharpening's episodes (2.4–4.4 paired s.e.), and
//! on fresh episodes the trained rows fell by 0.0018–0.0103 bits (docs/results/policy-quality.md).
//! On the type objective the same factors moved the four paper worlds' default plans by −0.0004 to
//! +0.0000 bits (20,000 episodes) and a 40×40 site's by −0.0007: too little to change the figures
//! measured there without it.

use anyhow::Result;
use shared::model::Model;
use shared::world::{derive_seed, Estimate, Objective, Outcome, SeedPurpose};

use crate::selection::config::PlanConfig;
use crate::selection::report::Sharpening;
use crate::training::episodes::Pool;
use crate::training::lstm::Lstm;
use crate::training::scorer::evaluate_on_pool;

/// The factors tried, after 1 (the policies as trained).
pub const FACTORS: [f32; 3] = [2.0, 4.0, 8.0];

/// Episodes each factor is tried on: on the paper worlds the gains were 0.001–0.01 bits, and a plan's
/// 2,000 evaluation episodes give paired standard errors of 0.005–0.011 there, too wide to tell any
/// apart; 20,000 give 0.0005–0.0038.
pub const SHARPENING_EPISODES: usize = 20_000;

/// The objectives a plan sharpens its policies on (see the module's doc).
pub fn sharpens(objective: Objective) -> bool {
    objective == Objective::Trajectory
}

/// On an objective that [`sharpens`], tries every factor of [`FACTORS`] on the whole selection and
/// keeps the one with the least objective if it beats the policies as trained by more than
/// [`shared::world::CLEAR_STD_ERRORS`] paired standard errors, replacing `selected`'s networks; `None` on other
/// objectives.
pub(crate) fn sharpen(model: &Model, config: &PlanConfig, selected: &mut [(u32, Lstm)]) -> Result<Option<Sharpening>> {
    let objective = config.train.objective;
    if !sharpens(objective) || selected.is_empty() {
        return Ok(None);
    }
    let pool = Pool::generate(model, derive_seed(config.seed, SeedPurpose::Sharpening, 0), &[], 0, SHARPENING_EPISODES);
    let team = |factor: f32| -> Vec<f64> {
        let networks: Vec<(usize, Lstm)> = selected.iter().map(|(id, l)| (model.sensor_index(*id).expect("checked"), l.sharpened(factor))).collect();
        let with: Vec<(usize, &Lstm)> = networks.iter().map(|(s, l)| (*s, l)).collect();
        Outcome::entropies(&evaluate_on_pool(model, objective, &pool, &with))
    };
    let trained = team(1.0);
    let tried: Vec<(f32, Estimate)> = FACTORS.iter().map(|&f| (f, Estimate::paired_difference(&team(f), &trained))).collect();
    let best = tried.iter().min_by(|a, b| a.1.mean.total_cmp(&b.1.mean)).expect("factors");
    let factor = if best.1.clearly_negative() { best.0 } else { 1.0 };
    if factor != 1.0 {
        for (_, l) in selected.iter_mut() {
            *l = l.sharpened(factor);
        }
    }
    Ok(Some(Sharpening { factor, tried }))
}

/// What sharpening did, in words.
pub fn describe(s: &Sharpening) -> String {
    let tried: Vec<String> = s.tried.iter().map(|(f, d)| format!("× {f}: {:+.4} ± {:.4}", d.mean, d.std_error)).collect();
    let kept = if s.factor == 1.0 { "kept as trained (no factor better by over two paired s.e.)".to_string() } else { format!("sharpened: action logits × {}", s.factor) };
    format!("policies {kept}; each factor minus as trained on {SHARPENING_EPISODES} episodes of their own, bits: {}", tried.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::SensingPolicy;
    use crate::training::lstm::FrozenLstm;
    use rand::SeedableRng;
    use shared::{Observation, ViewAction};

    /// On the trajectory objective every factor's figure is the paired difference of the teams on the
    /// sharpening's episodes, and the factor kept is the best one exactly when it is better by over two
    /// paired s.e., the networks then replaced by their sharpened selves; on the type objective nothing.
    #[test]
    fn sharpening_tries_every_factor_and_keeps_one_by_its_rule() {
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        let mut kept = Vec::new();
        for (objective, imitation) in [(Objective::Trajectory, 0), (Objective::Trajectory, 30), (Objective::Type, 30)] {
            let train = crate::training::config::TrainConfig {
                embedding: 8,
                hidden: 8,
                samples: 20,
                imitate_myopic: imitation,
                imitation_learning_rate: Some(0.05),
                ..crate::training::config::TrainConfig::paper(objective, crate::training::config::Estimator::Stepwise)
            };
            let config = PlanConfig { candidates: vec![0, 1, 2], k: 2, train, eval_samples: 100, seed: 4, refine: 0, schedule: Default::default(), lazy_margin_bits: None, shortlist: None };
            let trained: Vec<(u32, Lstm)> = [0usize, 2].iter().map(|&s| (model.sensors()[s].id, crate::training::warm_start::starting_network(&model, &train, s, 7))).collect();
            let mut selected = trained.clone();
            let Some(sharpening) = sharpen(&model, &config, &mut selected).unwrap() else {
                assert_eq!(objective, Objective::Type);
                assert_eq!(selected, trained, "nothing sharpened on the type objective");
                continue;
            };
            assert_eq!(objective, Objective::Trajectory);
            let pool = Pool::generate(&model, derive_seed(4, SeedPurpose::Sharpening, 0), &[], 0, SHARPENING_EPISODES);
            let team = |factor: f32| {
                let networks: Vec<(usize, Lstm)> = trained.iter().map(|(id, l)| (model.sensor_index(*id).unwrap(), l.sharpened(factor))).collect();
                let with: Vec<(usize, &Lstm)> = networks.iter().map(|(s, l)| (*s, l)).collect();
                Outcome::entropies(&evaluate_on_pool(&model, objective, &pool, &with))
            };
            let as_trained = team(1.0);
            assert_eq!(sharpening.tried.iter().map(|t| t.0).collect::<Vec<_>>(), FACTORS);
            for &(factor, d) in &sharpening.tried {
                let again = Estimate::paired_difference(&team(factor), &as_trained);
                assert_eq!((d.mean, d.std_error), (again.mean, again.std_error), "factor {factor}");
            }
            let best = sharpening.tried.iter().min_by(|a, b| a.1.mean.total_cmp(&b.1.mean)).unwrap();
            let expected = if best.1.mean < -2.0 * best.1.std_error { best.0 } else { 1.0 };
            assert_eq!(sharpening.factor, expected, "{sharpening:?}");
            let replaced: Vec<(u32, Lstm)> = trained.iter().map(|(id, l)| (*id, if expected == 1.0 { l.clone() } else { l.sharpened(expected) })).collect();
            assert_eq!(selected, replaced);
            kept.push(sharpening.factor);
        }
        assert_eq!(kept.len(), 2, "both trajectory cases sharpened or declined: {kept:?}");
    }

    /// A sharpened network picks the same most likely view after every history, with a distribution
    /// at least as sharp (no lower largest probability), and factor 1 changes nothing.
    #[test]
    fn sharpening_keeps_the_most_likely_view_and_sharpens() {
        let model = Model::new(&shared::scenario::builtin("tiny").unwrap()).unwrap();
        let config = crate::training::config::TrainConfig { embedding: 8, hidden: 8, ..crate::training::config::TrainConfig::paper(Objective::Type, crate::training::config::Estimator::Stepwise) };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for sensor in 0..model.sensors().len() {
            let lstm = Lstm::init(config.shape(&model, sensor), &mut rng);
            assert_eq!(lstm.sharpened(1.0), lstm);
            let (plain, sharp) = (FrozenLstm::new(lstm.clone()), FrozenLstm::new(lstm.sharpened(4.0)));
            let (mut a, mut b) = (vec![0.0; plain.memory_len()], vec![0.0; sharp.memory_len()]);
            plain.reset(&mut a);
            sharp.reset(&mut b);
            for step in 0..12 {
                let (p, q) = (plain.action_probabilities(&a), sharp.action_probabilities(&b));
                let argmax = |p: &[f64]| (0..ViewAction::COUNT).max_by(|&x, &y| p[x].total_cmp(&p[y])).unwrap();
                assert_eq!(argmax(&p), argmax(&q), "sensor {sensor}, step {step}: {p:?} {q:?}");
                assert!(q[argmax(&q)] >= p[argmax(&p)] - 1e-6, "sensor {sensor}, step {step}: {p:?} {q:?}");
                let view = ViewAction::ALL[step % ViewAction::COUNT];
                plain.observe(&mut a, view, Observation::NULL);
                sharp.observe(&mut b, view, Observation::NULL);
            }
        }
    }
}
