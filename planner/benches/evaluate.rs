//! Hot paths of evaluation: sampling + exact filtering of whole episodes.

use criterion::{criterion_group, criterion_main, Criterion};
use planner::evaluate::evaluate;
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
    group.finish();
}

criterion_group!(benches, evaluation);
criterion_main!(benches);
