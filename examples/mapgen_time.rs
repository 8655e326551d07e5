//! Times map generation: `cargo run --release --example mapgen_time -- 1024`.
fn main() {
    let size: u32 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1024);
    let p = deadstick::terrain::TerrainParams {
        size,
        ..Default::default()
    };
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let m = deadstick::terrain::generate(&p, 7);
        println!(
            "{size}: {:.1} ms, {} obstacles",
            t.elapsed().as_secs_f64() * 1e3,
            m.obstacles.len()
        );
    }
}
