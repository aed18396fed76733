//! Hot paths of evaluation: sampling + exact filtering of whole episodes, at paper size and on a
//! generated 100×100 site; and the information-gain policies (the warm starts' teachers and the
//! comparisons' baselines), whose decisions cost more than the filter.

use criterion::{criterion_group, criterion_main, Criterion};
use planner::evaluation::evaluate;
use planner::generate::{building, BuildingSpec};
use planner::policy::myopic::{Lookahead, Myopic};
use planner::policy::{SensingPolicy, Uniform};
use planner::policy::team::Participant;
use shared::model::Model;
use shared::scenario::builtin;
use shared::world::Objective;

fn evaluation(c: &mut Criterion) {
    let model = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
    let policy = Uniform;
    let participants: Vec<Participant<'_>> = [2u32, 3, 4, 6, 8]
        .iter()
        .map(|&id| Participant { sensor: model.sensor_index(id).unwrap(), policy: &policy })
        .collect();
    let one_core = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut group = c.benchmark_group("evaluate");
    group.sample_size(10);
    for objective in [Objective::Type, Objective::Trajectory] {
        group.bench_function(format!("10k_episodes_5_sensors_T15_{objective:?}_1_thread"), |b| {
            b.iter(|| one_core.install(|| evaluate(&model, &participants, objective, 10_000, 1).unwrap()))
        });
    }
    // The site of BENCHMARKS.md (`scenario generate building --size 100x100 --sensors 60 --types 3
    // --horizon 80 --seed 1`), sensors 0–9: the batched filter over about 7000 states with emissions.
    let site = Model::new(&building(&BuildingSpec { width: 100, height: 100, sensors: 60, types: 3, horizon: 80, seed: 1 }).unwrap()).unwrap();
    let participants: Vec<Participant<'_>> = (0..10).map(|sensor| Participant { sensor, policy: &policy }).collect();
    group.bench_function("1k_episodes_10_sensors_100x100_T80_Type_1_thread", |b| {
        b.iter(|| one_core.install(|| evaluate(&site, &participants, Objective::Type, 1000, 1).unwrap()))
    });
    group.finish();
}

/// Each participant its own information-gain policy, `make(model, sensor)`.
fn run_policies<'m, P: SensingPolicy>(model: &'m Model, sensors: &[usize], episodes: usize, make: impl Fn(&'m Model, usize) -> P) -> f64 {
    let policies: Vec<P> = sensors.iter().map(|&s| make(model, s)).collect();
    let participants: Vec<Participant<'_>> = sensors.iter().zip(&policies).map(|(&sensor, policy)| Participant { sensor, policy: policy as &dyn SensingPolicy }).collect();
    evaluate(model, &participants, Objective::Type, episodes, 1).unwrap().entropy_bits
}

fn information_gain_policies(c: &mut Criterion) {
    let paper = Model::new(&builtin("paper-stoch-large").unwrap()).unwrap();
    let table1: Vec<usize> = [4u32, 5, 6, 8, 7].iter().map(|&id| paper.sensor_index(id).unwrap()).collect();
    let site = Model::new(&building(&BuildingSpec { width: 100, height: 100, sensors: 60, types: 3, horizon: 80, seed: 1 }).unwrap()).unwrap();
    let one_core = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut group = c.benchmark_group("policies");
    group.sample_size(10);
    group.bench_function("myopic_1k_episodes_table1_set_1_thread", |b| b.iter(|| one_core.install(|| run_policies(&paper, &table1, 1000, Myopic::new))));
    group.bench_function("lookahead_200_episodes_table1_set_1_thread", |b| b.iter(|| one_core.install(|| run_policies(&paper, &table1, 200, Lookahead::new))));
    let ten: Vec<usize> = (0..10).collect();
    group.bench_function("myopic_10_episodes_10_sensors_100x100_T80_1_thread", |b| b.iter(|| one_core.install(|| run_policies(&site, &ten, 10, Myopic::new))));
    group.finish();
}

criterion_group!(benches, evaluation, information_gain_policies);
criterion_main!(benches);
