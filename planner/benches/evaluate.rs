//! Hot paths of evaluation: sampling + exact filtering of whole episodes, at paper size and on a
//! generated 100×100 site.

use criterion::{criterion_group, criterion_main, Criterion};
use planner::evaluate::evaluate;
use planner::generate::{building, BuildingSpec};
use planner::policy::Uniform;
use planner::team::Participant;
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

criterion_group!(benches, evaluation);
criterion_main!(benches);
