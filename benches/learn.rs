//! Learning speed on candle's CPU backend, side by side with the numpy peer
//! `../shared/peers/mbop_ref.py` (numpy + OpenBLAS, same shapes) when python3 with numpy is
//! there (`DEADSTICK_PYTHON`, `DEADSTICK_PEERS`; `DEADSTICK_NO_PEER=1` skips it).
//!
//! * Training: AdamW steps per second at batch 512 on a 2 × 500 dynamics network, the engine's
//!   fused trainer beside candle's autograd with candle-nn's AdamW, alternating; the achieved
//!   GFLOP/s (forward + backward = 3 × the forward FLOPs) and a plain matmul of the largest
//!   layer's shape (512 × 500 × 500), the ceiling.
//! * MBOP-TrajOpt: decision time for N = 100, H = 10 with 1, 64 and 1 000 aircraft (2 × 500
//!   networks, as the peer), its GFLOP/s and the ceiling matmul (B·N × 500 × 500), with
//!   gemm's own choice of kernels; then the same decisions with its FMA kernels named
//!   (`DEADSTICK_MATMUL=fma`, `learn::MatmulKernels`), which on an AVX-512 CPU is what the
//!   portable choice costs.
//!
//! `cargo bench --bench learn` (medians; `DEADSTICK_BENCH_QUICK=1` for fewer repeats).
use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use deadstick::bench_support::median;
use deadstick::learn::fused::FusedTrainer;
use deadstick::learn::train::{TrainNet, random_net};
use deadstick::learn::{MatmulKernels, MbopParams, ModelKind, NetConfig, trajopt};
use std::time::Instant;

fn time<F: FnMut()>(reps: usize, mut f: F) -> f64 {
    f();
    median(
        (0..reps)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn matmul_rate(m: usize, reps: usize) -> f64 {
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1.0, (m, 500), &dev).expect("x");
    let w = Tensor::randn(0f32, 1.0, (500, 500), &dev).expect("w");
    let t = time(reps, || {
        let _ = x.matmul(&w).expect("matmul");
    });
    2.0 * (m * 500 * 500) as f64 / t
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let quick = std::env::var_os("DEADSTICK_BENCH_QUICK").is_some();
    let net = NetConfig::default();
    // Training.
    let v1 = deadstick::observation::ObsVersion::V1;
    let t = TrainNet::new(ModelKind::Dynamics, &net, v1).expect("net");
    let (din, dout) = (
        ModelKind::Dynamics.in_dim(v1),
        ModelKind::Dynamics.out_dim(v1),
    );
    let dev = Device::Cpu;
    let x = Tensor::randn(0f32, 1.0, (512, din), &dev).expect("x");
    let y = Tensor::randn(0f32, 1.0, (512, dout), &dev).expect("y");
    let (xs, ys) = (
        x.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("x"),
        y.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("y"),
    );
    let steps = if quick { 20 } else { 100 };
    let fwd: u64 = [(10usize, 500usize), (500, 500), (500, 10)]
        .iter()
        .map(|&(i, o)| 2 * (i * o) as u64)
        .sum();
    let train_flops = 3.0 * 512.0 * fwd as f64;
    // The engine's trainer and candle's autograd with candle-nn's AdamW, alternating so both
    // see the same machine; then the ceiling.
    let mut fused = FusedTrainer::new(&t, 1e-3, 1e-4).expect("trainer");
    let mut opt = candle_nn::AdamW::new(t.vars.all_vars(), Default::default()).expect("adamw");
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        ours.push(
            time(1, || {
                for _ in 0..steps {
                    fused.step(&xs, &ys, 512);
                }
            }) / steps as f64,
        );
        theirs.push(
            time(1, || {
                for _ in 0..steps {
                    let l = t.loss(&x, &y).expect("loss");
                    opt.backward_step(&l).expect("step");
                }
            }) / steps as f64,
        );
    }
    let (ours, theirs) = (median(ours), median(theirs));
    let ceiling_512 = matmul_rate(512, if quick { 20 } else { 100 });
    println!("Training (dynamics 10-500-500-10, batch 512, AdamW):");
    for (who, per_step) in [("engine (fused)", ours), ("candle autograd", theirs)] {
        println!(
            "  {who:<16} {:>4.0} steps/s, {:>6.1} GFLOP/s; matmul 512x500x500 ceiling {:.1} GFLOP/s -> {:.0}% of the ceiling",
            1.0 / per_step,
            train_flops / per_step / 1e9,
            ceiling_512 / 1e9,
            100.0 * train_flops / per_step / ceiling_512
        );
    }
    println!("  engine is {:.2}x candle autograd's speed", theirs / ours);
    // MBOP.
    let policy = random_net(ModelKind::Policy, &net, 1).expect("policy");
    let dynamics = random_net(ModelKind::Dynamics, &net, 2).expect("dynamics");
    let value = random_net(ModelKind::Value, &net, 3).expect("value");
    let p = MbopParams::default();
    println!(
        "MBOP-TrajOpt (N {}, H {}, 2 x 500 networks):",
        p.n, p.horizon
    );
    let mut ours = Vec::new();
    // gemm's own choice of kernels first, whatever DEADSTICK_MATMUL says; then, per size, its
    // FMA kernels by name.
    deadstick::learn::set_matmul_kernels(MatmulKernels::Native).expect("native");
    // DEADSTICK_BENCH_SIZES=1,64 picks the aircraft counts (default 1, 64, 1000).
    let sizes: Vec<usize> = std::env::var("DEADSTICK_BENCH_SIZES")
        .ok()
        .map(|v| v.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1, 64, 1000]);
    for &b in &sizes {
        let obs: Vec<f32> = (0..b * 9).map(|i| (i % 7) as f32 * 0.1).collect();
        let mut plans = vec![0f32; b * p.horizon];
        let noise: Vec<f32> = (0..b * p.n * p.horizon)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        let reps = match (b, quick) {
            (1000, true) => 1,
            (1000, false) => 3,
            (_, true) => 3,
            _ => 10,
        };
        let sec = time(reps, || {
            trajopt(
                &policy, &dynamics, &value, &p, 0.52, &obs, &mut plans, &noise,
            )
            .expect("trajopt");
        });
        let flops = p.flops(b, &policy, &dynamics, &value) as f64;
        let ceiling = matmul_rate(b * p.n, reps.max(3));
        println!(
            "  B = {b:>4}: {:>9.2} ms/decision, {:>6.1} GFLOP/s; matmul {}x500x500 ceiling {:.1} GFLOP/s -> {:.0}%",
            sec * 1e3,
            flops / sec / 1e9,
            b * p.n,
            ceiling / 1e9,
            100.0 * flops / sec / ceiling
        );
        ours.push((b, sec, ceiling));
        // The same decisions with gemm's FMA kernels named (`DEADSTICK_MATMUL=fma`, the
        // golden tests' choice): on a CPU without AVX-512 the very kernels gemm picks itself.
        if deadstick::learn::set_matmul_kernels(MatmulKernels::Fma).is_ok() {
            let fma = time(reps, || {
                trajopt(
                    &policy, &dynamics, &value, &p, 0.52, &obs, &mut plans, &noise,
                )
                .expect("trajopt");
            });
            deadstick::learn::set_matmul_kernels(MatmulKernels::Native).expect("native");
            println!(
                "           with DEADSTICK_MATMUL=fma {:>9.2} ms/decision -> gemm's own choice is {:.2}x as fast",
                fma * 1e3,
                fma / sec
            );
        }
    }
    if std::env::var_os("DEADSTICK_NO_PEER").is_some() {
        return;
    }
    let dir = std::env::var("DEADSTICK_PEERS").unwrap_or_else(|_| "../shared/peers".into());
    let py = std::env::var("DEADSTICK_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(py)
        .arg(std::path::Path::new(&dir).join("mbop_ref.py"))
        .args(["--repeats", if quick { "1" } else { "3" }])
        .output();
    let text = out
        .map(|o| String::from_utf8_lossy(&o.stdout).to_string())
        .unwrap_or_default();
    let mut any = false;
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let Some(b) = f.first().and_then(|v| v.parse::<usize>().ok()) else {
            continue;
        };
        let Some(ms) = f.get(2).and_then(|v| v.parse::<f64>().ok()) else {
            continue;
        };
        let peer_mm = f
            .get(7)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        if let Some(&(_, sec, mm)) = ours.iter().find(|o| o.0 == b) {
            any = true;
            println!(
                "  numpy peer B = {b:>4}: {ms:>9.2} ms/decision -> engine is {:.2}x the peer's speed; matmul ceiling numpy {peer_mm:.1} vs candle {:.1} GFLOP/s",
                ms / 1e3 / sec,
                mm / 1e9
            );
        }
    }
    if !any {
        println!("  numpy peer: not run (set DEADSTICK_PYTHON to a python with numpy)");
    }
}
