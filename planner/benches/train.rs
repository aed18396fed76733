//! One policy-gradient iteration (sampling, filter, LSTM forward, BPTT, Adam)
//! at paper size and around it, and on a generated 100×100 site, on one core.

use criterion::{criterion_group, criterion_main, Criterion};
use planner::generate::{building, BuildingSpec};
use planner::training::lstm::Lstm;
use planner::training::episodes::{Episodes, Pool};
use planner::training::train::CandidateTrainer;
use planner::training::config::{default_hidden, Estimator, TrainConfig};
use planner::training::warm_start::initial_network;
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;

const POOL_ITERATIONS: usize = 20;

fn setup(horizon: u32, frozen: &[u32], config: &TrainConfig) -> (Model, Vec<(usize, Lstm)>) {
    let mut s = builtin("paper-stoch-large").unwrap();
    s.horizon = horizon;
    setup_model(Model::new(&s).unwrap(), frozen, config)
}

fn setup_model(model: Model, frozen: &[u32], config: &TrainConfig) -> (Model, Vec<(usize, Lstm)>) {
    let nets = frozen.iter().map(|&id| {
        let p = model.sensor_index(id).unwrap();
        (p, initial_network(&model, config, p, 11))
    }).collect();
    (model, nets)
}

fn bench_iteration(c: &mut Criterion, name: &str, horizon: u32, frozen: &[u32], config: TrainConfig) {
    let (model, nets) = setup(horizon, frozen, &config);
    bench_model_iteration(c, name, model, nets, 4, config);
}

fn bench_model_iteration(c: &mut Criterion, name: &str, model: Model, nets: Vec<(usize, Lstm)>, candidate_id: u32, config: TrainConfig) {
    let with: Vec<(usize, &Lstm)> = nets.iter().map(|(p, l)| (*p, l)).collect();
    let pool = Episodes::new(&model, 1, &with, POOL_ITERATIONS * config.samples, config.samples);
    let candidate = model.sensor_index(candidate_id).unwrap();
    let mut trainer = CandidateTrainer::new(&model, &pool, candidate, &config, 3);
    let mut it = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            trainer.iteration(it % POOL_ITERATIONS);
            it += 1;
        })
    });
}

fn iterations(c: &mut Criterion) {
    rayon::ThreadPoolBuilder::new().num_threads(1).build_global().ok();
    let paper = TrainConfig::paper(Objective::Type, Estimator::Paper);
    bench_iteration(c, "pg_iteration/paper_M100_T15_H64_4_frozen", 15, &[2, 3, 6, 8], paper);
    bench_iteration(c, "pg_iteration/paper_M100_T15_H64_4_frozen_stepwise", 15, &[2, 3, 6, 8], TrainConfig { estimator: Estimator::Stepwise, ..paper });
    bench_iteration(c, "pg_iteration/paper_M100_T15_H64_4_frozen_counterfactual", 15, &[2, 3, 6, 8], TrainConfig { estimator: Estimator::Counterfactual, ..paper });
    bench_iteration(c, "pg_iteration/M100_T15_H64_0_frozen", 15, &[], paper);
    bench_iteration(c, "pg_iteration/M100_T15_H64_2_frozen", 15, &[2, 3], paper);
    bench_iteration(c, "pg_iteration/M50_T15_H64_4_frozen", 15, &[2, 3, 6, 8], TrainConfig { samples: 50, ..paper });
    bench_iteration(c, "pg_iteration/M200_T15_H64_4_frozen", 15, &[2, 3, 6, 8], TrainConfig { samples: 200, ..paper });
    bench_iteration(c, "pg_iteration/M100_T30_H64_4_frozen", 30, &[2, 3, 6, 8], paper);
    bench_iteration(c, "pg_iteration/M100_T15_H32_4_frozen", 15, &[2, 3, 6, 8], TrainConfig { hidden: 32, embedding: 32, ..paper });
    bench_iteration(c, "pg_iteration/M100_T15_H128_4_frozen", 15, &[2, 3, 6, 8], TrainConfig { hidden: 128, embedding: 128, ..paper });
    bench_iteration(c, "pg_iteration/trajectory_M100_T15_H64_4_frozen", 15, &[2, 3, 6, 8], TrainConfig { objective: Objective::Trajectory, ..paper });
    #[cfg(feature = "torch")]
    {
        tch::set_num_threads(1);
        let torch = TrainConfig { backend: planner::training::config::Backend::TorchCpu, ..paper };
        bench_iteration(c, "pg_iteration/paper_M100_T15_H64_4_frozen_torch_cpu", 15, &[2, 3, 6, 8], torch);
        // Where libtorch's per-operator overhead is spread over more work.
        let large = TrainConfig { samples: 1000, hidden: 128, embedding: 128, ..paper };
        bench_iteration(c, "pg_iteration/large_M1000_T15_H128_4_frozen", 15, &[2, 3, 6, 8], large);
        bench_iteration(c, "pg_iteration/large_M1000_T15_H128_4_frozen_torch_cpu", 15, &[2, 3, 6, 8], TrainConfig { backend: planner::training::config::Backend::TorchCpu, ..large });
    }

    // A generated site (`scenario generate building --size 100x100 --sensors 60 --types 3 --horizon 80
    // --seed 1`): sensor 0 beside three frozen ones, where the batched filter dominates.
    let site = || Model::new(&building(&BuildingSpec { width: 100, height: 100, sensors: 60, types: 3, horizon: 80, seed: 1 }).unwrap()).unwrap();
    for estimator in [Estimator::Stepwise, Estimator::Counterfactual] {
        let config = TrainConfig { estimator, ..paper };
        let (model, nets) = setup_model(site(), &[1, 2, 3], &config);
        bench_model_iteration(c, &format!("pg_iteration/site_100x100_T80_M100_3_frozen_{estimator:?}").to_lowercase(), model, nets, 0, config);
    }
    // The same at the width a site trains with unless told (`default_hidden`), against the paper's above.
    let site_width = default_hidden(site().state_count());
    for estimator in [Estimator::Stepwise, Estimator::Counterfactual] {
        let config = TrainConfig { estimator, hidden: site_width, ..paper };
        let (model, nets) = setup_model(site(), &[1, 2, 3], &config);
        bench_model_iteration(c, &format!("pg_iteration/site_100x100_T80_M100_H{site_width}_3_frozen_{estimator:?}").to_lowercase(), model, nets, 0, config);
    }
    let small_site = || Model::new(&building(&BuildingSpec { width: 40, height: 40, sensors: 30, types: 3, horizon: 40, seed: 1 }).unwrap()).unwrap();
    for hidden in [paper.hidden, site_width] {
        let config = TrainConfig { estimator: Estimator::Stepwise, hidden, ..paper };
        let (model, nets) = setup_model(small_site(), &[1, 2, 3], &config);
        bench_model_iteration(c, &format!("pg_iteration/site_40x40_T40_M100_H{hidden}_3_frozen_stepwise"), model, nets, 0, config);
    }

    // What the pool saves: sampling 100 episodes of 4 frozen LSTM sensors.
    let (model, nets) = setup(15, &[2, 3, 6, 8], &paper);
    let with: Vec<(usize, &Lstm)> = nets.iter().map(|(p, l)| (*p, l)).collect();
    c.bench_function("pool/100_episodes_4_frozen_lstms", |b| b.iter(|| Pool::generate(&model, 2, &with, 0, 100)));
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = iterations
}
criterion_main!(benches);
