//! A run folder's files and shard merging: [`write_report`] writes `results.json`,
//! `summary.csv`, `success.png` and a `sweep_<name>.png` per sweep (each atomically); [`merge_shards`] (`engine merge`) joins
//! the folders of `--shard I/N` runs of one scenario into the report of the single run.

use super::RunReport;

/// A run folder that cannot be written, or shard folders that cannot be merged.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The inputs do not make one run (says which folder and why).
    #[error("{0}")]
    Invalid(String),
}

/// Writes `results.json`, `summary.csv`, `success.png` and the sweep charts of a report into
/// `dir` (each to a temporary name, then renamed).
pub fn write_report(report: &RunReport, dir: &std::path::Path) -> Result<(), OutputError> {
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        crate::fsutil::write_atomic(&path, bytes).map_err(|source| OutputError::Io { path, source })
    };
    write("results.json", report.to_json().as_bytes())?;
    write(
        "summary.csv",
        super::evaluation::summary_csv(&report.evaluation).as_bytes(),
    )?;
    let png = super::evaluation::chart(&report.scenario.name, &report.evaluation)
        .map_err(|e| OutputError::Invalid(format!("drawing success.png: {e}")))?;
    write("success.png", &png)?;
    let mut sweeps: Vec<&str> = Vec::new();
    for c in &report.curves {
        if !sweeps.contains(&c.sweep.as_str()) {
            sweeps.push(&c.sweep);
        }
    }
    for sw in sweeps {
        let curves: Vec<_> = report.curves.iter().filter(|c| c.sweep == sw).collect();
        let name = format!("sweep_{sw}.png");
        let png =
            super::evaluation::curve_chart(&format!("{}: {sw}", report.scenario.name), &curves)
                .map_err(|e| OutputError::Invalid(format!("drawing {name}: {e}")))?;
        write(&name, &png)?;
    }
    Ok(())
}

/// `engine merge`: the aircraft of the shard run folders `dirs` (each run with `--shard I/N`
/// of the same scenario and seed, every shard exactly once), re-summarised as one run.
pub fn merge_shards(dirs: &[std::path::PathBuf]) -> Result<RunReport, OutputError> {
    let bad = |m: String| OutputError::Invalid(m);
    if dirs.is_empty() {
        return Err(bad("merge: name the shard run folders".into()));
    }
    let mut parts: Vec<RunReport> = Vec::new();
    for d in dirs {
        let p = d.join("results.json");
        let text = std::fs::read_to_string(&p).map_err(|source| OutputError::Io {
            path: p.clone(),
            source,
        })?;
        let r: RunReport = serde_json::from_str(&text)
            .map_err(|e| bad(format!("{}: not a results.json: {e}", p.display())))?;
        parts.push(r);
    }
    let n = parts[0].shard.map(|s| s.1).ok_or_else(|| {
        bad(format!(
            "{}: not a shard (run with --shard I/N)",
            dirs[0].display()
        ))
    })?;
    if n == 0 || n as usize > 1 << 20 {
        return Err(bad(format!(
            "{}: shard count {n} is out of range",
            dirs[0].display()
        )));
    }
    let mut seen = vec![false; n as usize];
    for (d, r) in dirs.iter().zip(&parts) {
        let (i, m) = r
            .shard
            .ok_or_else(|| bad(format!("{}: not a shard", d.display())))?;
        if m != n {
            return Err(bad(format!(
                "{}: shard of {m}, the others are of {n}",
                d.display()
            )));
        }
        if i >= n {
            return Err(bad(format!(
                "{}: shard {i}/{n} is out of range",
                d.display()
            )));
        }
        if seen[i as usize] {
            return Err(bad(format!("{}: shard {i}/{n} given twice", d.display())));
        }
        seen[i as usize] = true;
        if r.scenario.to_ron() != parts[0].scenario.to_ron() {
            return Err(bad(format!(
                "{}: ran another scenario (or seed) than {}",
                d.display(),
                dirs[0].display()
            )));
        }
    }
    if let Some(i) = seen.iter().position(|s| !s) {
        return Err(bad(format!("shard {i}/{n} is missing")));
    }
    let scenario = parts[0].scenario.clone();
    let order: std::collections::HashMap<&str, usize> = scenario
        .groups
        .iter()
        .enumerate()
        .map(|(k, g)| (g.name.as_str(), k))
        .collect();
    let mut aircraft: Vec<_> = parts
        .iter()
        .flat_map(|r| r.aircraft.iter().cloned())
        .collect();
    aircraft.sort_by_key(|a| {
        (
            order.get(a.group.as_str()).copied().unwrap_or(usize::MAX),
            a.index,
        )
    });
    Ok(RunReport::new(scenario, aircraft, None))
}
