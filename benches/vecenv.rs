//! Criterion bench: one step of the vector environment (`deadstick::vecenv`, the core of the
//! Python package) for 1, 64 and 1 024 environments of `scenarios/gym.ron`, with fixed
//! actions and Gymnasium's next-step auto-reset: the native side of the Python benchmark
//! (`python/bench/bench_env.py` prints the two side by side).
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use deadstick::observation::OBS_DIM;
use deadstick::scenario::Scenario;
use deadstick::vecenv::{Buffers, EnvOptions, VecEnv};

fn vecenv(c: &mut Criterion) {
    let s = Scenario::load("scenarios/gym.ron").expect("scenarios/gym.ron");
    let mut g = c.benchmark_group("vecenv_step");
    for &n in &[1usize, 64, 1024] {
        g.throughput(Throughput::Elements(n as u64));
        let mut env = VecEnv::new(&s, n, 0, EnvOptions::default()).expect("env");
        let lim = env.bank_limit();
        let actions: Vec<f32> = (0..n)
            .map(|i| lim * (((i * 7919) % 200) as f32 / 100.0 - 1.0))
            .collect();
        let (mut obs, mut rew) = (vec![0.0; n * OBS_DIM], vec![0.0; n]);
        let (mut term, mut trunc) = (vec![false; n], vec![false; n]);
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                env.step(
                    &actions,
                    Buffers {
                        obs: &mut obs,
                        reward: &mut rew,
                        terminated: &mut term,
                        truncated: &mut trunc,
                        image: None,
                    },
                )
                .expect("step")
            })
        });
    }
    g.finish();
}

criterion_group!(benches, vecenv);
criterion_main!(benches);
