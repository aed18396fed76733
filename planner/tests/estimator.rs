//! The Monte-Carlo estimator against exact enumeration, and the set-function
//! properties the paper proves for fixed policies, checked exactly.

use planner::evaluation::evaluate;
use planner::evaluation::exact::exact;
use planner::policy::{Cycle, Fixed, SensingPolicy, Uniform};
use planner::policy::team::Participant;
use shared::ViewAction;
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;

fn tiny(horizon: u32) -> Model {
    let mut s = builtin("tiny").unwrap();
    s.horizon = horizon;
    Model::new(&s).unwrap()
}

#[test]
fn monte_carlo_converges_to_the_exact_value() {
    let model = tiny(4);
    let (u, ne, c, se) = (Uniform, Fixed(ViewAction::NE), Cycle, Fixed(ViewAction::SE));
    type Case<'a> = (Vec<(usize, &'a dyn SensingPolicy)>, Objective);
    let cases: Vec<Case<'_>> = vec![
        (vec![(0, &ne), (1, &c)], Objective::Type),
        (vec![(1, &u)], Objective::Type),
        (vec![(0, &c), (2, &se)], Objective::Trajectory),
        (vec![(0, &ne), (1, &c), (2, &se)], Objective::Type),
    ];
    for (set, objective) in cases {
        let participants: Vec<Participant<'_>> = set.iter().map(|&(sensor, policy)| Participant { sensor, policy }).collect();
        let truth = exact(&model, &participants, objective, 2_000_000).unwrap();
        assert!((truth.total_probability - 1.0).abs() < 1e-9, "leaf probabilities sum to {}", truth.total_probability);
        let mc = evaluate(&model, &participants, objective, 100_000, 3).unwrap();
        let z = (mc.entropy_bits - truth.entropy_bits) / mc.std_error;
        assert!(z.abs() < 4.0, "{objective:?}: MC {} ± {} vs exact {}", mc.entropy_bits, mc.std_error, truth.entropy_bits);
        let za = (mc.accuracy - truth.accuracy) / mc.accuracy_std_error;
        assert!(za.abs() < 4.0, "accuracy: MC {} vs exact {}", mc.accuracy, truth.accuracy);
        // The estimator is not degenerate: sensors carry information here.
        assert!(truth.entropy_bits < if objective == Objective::Type { 0.97 } else { 6.0 });
    }
}

#[test]
fn no_sensor_leaves_the_prior_entropy_on_every_paper_scenario() {
    for name in ["paper-det-small", "paper-det-large", "paper-stoch-small", "paper-stoch-large"] {
        let model = Model::new(&builtin(name).unwrap()).unwrap();
        let e = evaluate(&model, &[], Objective::Type, 500, 1).unwrap();
        assert!((e.entropy_bits - 1.0).abs() < 1e-12, "{name}: {}", e.entropy_bits);
        assert!(e.std_error < 1e-12);
        // And a sensor lowers it beyond noise (the prior is exactly 1 bit, so the difference has this s.e.).
        let p = Uniform;
        let one = evaluate(&model, &[Participant { sensor: 4, policy: &p }], Objective::Type, 2000, 1).unwrap();
        assert!(1.0 - one.entropy_bits > 4.0 * one.std_error, "{name}: {} ± {}", one.entropy_bits, one.std_error);
    }
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
    let (u, c) = (Uniform, Cycle);
    let participants = [Participant { sensor: 2, policy: &u }, Participant { sensor: 4, policy: &c }, Participant { sensor: 8, policy: &u }];
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| evaluate(&model, &participants, Objective::Trajectory, 3000, 42).unwrap())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(5));
    let other_seed = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| evaluate(&model, &participants, Objective::Trajectory, 3000, 43).unwrap());
    assert_ne!(one, other_seed);
}

/// Exact objective values of every subset of the tiny scenario's three
/// sensors, indexed by bit mask.
fn all_subsets(model: &Model, policies: [&dyn SensingPolicy; 3], objective: Objective) -> Vec<f64> {
    (0u32..8)
        .map(|mask| {
            let participants: Vec<Participant<'_>> =
                (0..3).filter(|i| mask & (1 << i) != 0).map(|i| Participant { sensor: i, policy: policies[i] }).collect();
            exact(model, &participants, objective, 5_000_000).unwrap().entropy_bits
        })
        .collect()
}

#[test]
fn adding_a_sensor_never_raises_entropy_and_trajectory_gains_diminish() {
    let model = tiny(3);
    let (ne, sw, se, c) = (Fixed(ViewAction::NE), Fixed(ViewAction::SW), Fixed(ViewAction::SE), Cycle);
    let policy_sets: [[&dyn SensingPolicy; 3]; 3] = [[&ne, &sw, &se], [&c, &c, &c], [&se, &c, &ne]];
    let mut type_violations = 0;
    for policies in policy_sets {
        let h_type = all_subsets(&model, policies, Objective::Type);
        let h_path = all_subsets(&model, policies, Objective::Trajectory);
        // g(A) = I(Z; Y_A) and f(A) = I(X_e; Y_A), exactly.
        let g: Vec<f64> = h_type.iter().map(|h| h_type[0] - h).collect();
        let f: Vec<f64> = h_path.iter().map(|h| h_path[0] - h).collect();
        // The observations depend on the type only through the path: data processing, g ≤ f.
        for a in 0..8 {
            assert!(g[a] >= -1e-12 && g[a] <= f[a] + 1e-12, "I(Z; Y_{a:03b}) = {} outside [0, I(X_e; Y) = {}]", g[a], f[a]);
        }
        // Lemma 5's ε, so that (1 − ε) f ≤ g ≤ f.
        let epsilon = (1..8).filter(|&a| f[a] > 1e-12).map(|a| (f[a] - g[a]) / f[a]).fold(0.0f64, f64::max);
        for u in 0..8usize {
            for j in 0..3 {
                let bj = 1 << j;
                if u & bj != 0 {
                    continue;
                }
                for (objective, h) in [(Objective::Type, &h_type), (Objective::Trajectory, &h_path)] {
                    // Monotone: more sensors, less entropy (Prop. / Lemma 4 and 5).
                    assert!(h[u | bj] <= h[u] + 1e-12, "{objective:?}: H({:03b}) = {} > H({u:03b}) = {}", u | bj, h[u | bj], h[u]);
                }
                for k in 0..3 {
                    let bk = 1 << k;
                    if k == j || u & bk != 0 {
                        continue;
                    }
                    // Lemma 4: I(X_e; Y_A) is submodular for fixed policies.
                    let (small, large) = (f[u | bj] - f[u], f[u | bk | bj] - f[u | bk]);
                    assert!(large <= small + 1e-12, "gain of {j} in I(X_e; Y) grew from {small} to {large} when {k} joined {u:03b}");
                    // Lemma 5 only bounds how much a gain in I(Z; Y) can grow: with f submodular and
                    // (1 − ε) f ≤ g ≤ f, g_B(j) − g_A(j) ≤ ε (f(B) + f(A ∪ j)) for A ⊆ B.
                    let (small, large) = (g[u | bj] - g[u], g[u | bk | bj] - g[u | bk]);
                    let bound = epsilon * (f[u | bk] + f[u | bj]);
                    assert!(large - small <= bound + 1e-12, "gain of {j} in I(Z; Y) grew by {} when {k} joined {u:03b}, past Lemma 5's {bound}", large - small);
                    type_violations += (large > small + 1e-12) as usize;
                }
            }
        }
    }
    eprintln!("type objective: {type_violations} local diminishing-gain violations on the tiny scenario, each within Lemma 5's bound");
}
