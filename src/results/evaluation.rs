//! The evaluation report: success per controller × condition with confidence intervals (the
//! paper's Figure 9 and beyond), from a run's per-aircraft results.
//!
//! Groups made by a scenario's `evaluation` matrix carry their cell (condition, controller,
//! seed); any other group counts as its own condition (its name) with its controller label
//! and one seed. Per (condition, controller) [`EvalRow`] holds:
//!
//! * the success rate (safe landing in the target field) over all trials with a 95% Wilson
//!   score interval, and the mean ± standard deviation of the per-seed rates;
//! * the safe-landing rate anywhere;
//! * crash causes: tree, water, damage, out of bounds, timeout, controller failure;
//! * the distance from the stopping point to the goal of the aircraft that landed safely
//!   (median and 90th percentile).
//!
//! [`summary_csv`], [`table`] and [`chart`] present it; `engine run` writes them as
//! `summary.csv` and `success.png` beside `results.json`, which also holds the rows.

use super::RunReport;
use crate::episode::Outcome;
use crate::health::CrashCause;
use crate::plot::Bar;
use serde::{Deserialize, Serialize};

/// One (condition, controller) cell of the report, pooled over seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Condition.
    pub condition: String,
    /// Controller.
    pub controller: String,
    /// Seeds.
    pub seeds: usize,
    /// Trials.
    pub n: usize,
    /// Safe landings in the target field.
    pub success: usize,
    /// Success rate.
    pub rate: f64,
    /// 95% Wilson interval, low end.
    pub wilson_lo: f64,
    /// 95% Wilson interval, high end.
    pub wilson_hi: f64,
    /// Mean of the per-seed success rates.
    pub seed_mean: f64,
    /// Standard deviation of the per-seed success rates (sample SD; 0 for one seed).
    pub seed_sd: f64,
    /// Safe landings anywhere, rate.
    pub landed_rate: f64,
    /// Crashes into trees.
    pub tree: usize,
    /// Touchdowns or roll-outs into water.
    pub water: usize,
    /// Health exhausted by rocks, stumps or crops.
    pub damage: usize,
    /// Left the map or climbed above the ceiling.
    pub out_of_bounds: usize,
    /// Still flying at the step limit.
    pub timeout: usize,
    /// Controller failures.
    pub controller_failure: usize,
    /// Median distance to the goal of the safe landings, m (none without landings).
    pub dist_median_m: Option<f64>,
    /// 90th percentile of that distance, m (none without landings).
    pub dist_p90_m: Option<f64>,
    /// Trials whose goal was reachable from the start ([`crate::sites::Feasibility`]).
    #[serde(default)]
    pub feasible: usize,
    /// Successes among those.
    #[serde(default)]
    pub success_feasible: usize,
    /// Success rate among feasible trials (none without any).
    #[serde(default)]
    pub rate_feasible: Option<f64>,
    /// Its 95% Wilson interval, low end.
    #[serde(default)]
    pub wilson_lo_feasible: Option<f64>,
    /// Its 95% Wilson interval, high end.
    #[serde(default)]
    pub wilson_hi_feasible: Option<f64>,
    /// Trials from which some site of the map was reachable.
    #[serde(default)]
    pub any_feasible: usize,
    /// Mean regret (quality of the best reachable site less the goal's) over the trials from
    /// which some site was reachable.
    #[serde(default)]
    pub regret_mean: Option<f64>,
}

/// One step of a sweep's curve for one controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// The swept value.
    pub value: f64,
    /// Trials.
    pub n: usize,
    /// Success rate, with its 95% Wilson interval.
    pub rate: f64,
    /// Interval low end.
    pub lo: f64,
    /// Interval high end.
    pub hi: f64,
    /// Trials whose goal was reachable.
    pub feasible: usize,
    /// Success among those (none without any).
    pub rate_feasible: Option<f64>,
}

/// Success against severity for one (sweep, controller).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepCurve {
    /// Sweep name.
    pub sweep: String,
    /// What is swept (axis label).
    pub quantity: String,
    /// Controller.
    pub controller: String,
    /// The steps in the sweep's order.
    pub points: Vec<CurvePoint>,
}

/// The curves of every sweep of the run's evaluation, from its rows.
pub fn curves(r: &RunReport) -> Vec<SweepCurve> {
    let Some(ev) = &r.scenario.evaluation else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for sw in &ev.sweeps {
        for c in &ev.controllers {
            let points: Vec<CurvePoint> = sw
                .values
                .iter()
                .filter_map(|&v| {
                    let name = sw.condition_name(v);
                    let row = r
                        .evaluation
                        .iter()
                        .find(|e| e.condition == name && e.controller == c.name)?;
                    Some(CurvePoint {
                        value: v as f64,
                        n: row.n,
                        rate: row.rate,
                        lo: row.wilson_lo,
                        hi: row.wilson_hi,
                        feasible: row.feasible,
                        rate_feasible: row.rate_feasible,
                    })
                })
                .collect();
            if !points.is_empty() {
                out.push(SweepCurve {
                    sweep: sw.name.clone(),
                    quantity: sw.field.label(),
                    controller: c.name.clone(),
                    points,
                });
            }
        }
    }
    out
}

/// The chart of one sweep: success against the swept value, a line per controller with its
/// Wilson band, PNG bytes.
pub fn curve_chart(title: &str, curves: &[&SweepCurve]) -> Result<Vec<u8>, String> {
    let series: Vec<crate::plot::Curve> = curves
        .iter()
        .map(|c| crate::plot::Curve {
            name: c.controller.clone(),
            points: c
                .points
                .iter()
                .map(|p| (p.value, p.rate, p.lo, p.hi))
                .collect(),
        })
        .collect();
    let x_label = curves.first().map_or(String::new(), |c| c.quantity.clone());
    crate::plot::curve_chart(title, &x_label, "success rate (95% Wilson band)", &series)
}

/// The 95% Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (n, p) = (n as f64, k as f64 / n as f64);
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}

/// Linear-interpolated quantile of sorted values (none for no values).
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos - pos.floor());
    let j = (i + 1).min(sorted.len() - 1);
    Some(sorted[i] + f * (sorted[j] - sorted[i]))
}

fn opt(v: Option<f64>, width: usize) -> String {
    match v {
        Some(x) => format!("{x:>width$.0}"),
        None => format!("{:>width$}", "-"),
    }
}

/// The report rows of a run, conditions in scenario order, controllers in order within.
pub fn evaluate(r: &RunReport) -> Vec<EvalRow> {
    // Cell of every group, by name.
    let cells: Vec<(String, String, String, u32)> = r
        .scenario
        .groups
        .iter()
        .map(|g| match &g.cell {
            Some(c) => (
                g.name.clone(),
                c.condition.clone(),
                c.controller.clone(),
                c.seed,
            ),
            None => (g.name.clone(), g.name.clone(), g.controller.label(), 0),
        })
        .collect();
    // Keys in first-seen order, and every aircraft's row under its key, in one pass each (a
    // matrix may have very many cells).
    let mut keys: Vec<(String, String)> = Vec::new();
    let mut key_index: std::collections::HashMap<(&str, &str), usize> =
        std::collections::HashMap::new();
    for (_, cond, ctrl, _) in &cells {
        key_index
            .entry((cond.as_str(), ctrl.as_str()))
            .or_insert_with(|| {
                keys.push((cond.clone(), ctrl.clone()));
                keys.len() - 1
            });
    }
    let cell_of: std::collections::HashMap<&str, (usize, u32)> = cells
        .iter()
        .map(|(g, c, k, s)| (g.as_str(), (key_index[&(c.as_str(), k.as_str())], *s)))
        .collect();
    let mut rows_of: Vec<Vec<(u32, &super::AircraftResult)>> = vec![Vec::new(); keys.len()];
    for a in &r.aircraft {
        if let Some(&(k, s)) = cell_of.get(a.group.as_str()) {
            rows_of[k].push((s, a));
        }
    }
    keys.into_iter()
        .zip(rows_of)
        .filter_map(|((cond, ctrl), rows)| {
            if rows.is_empty() {
                return None;
            }
            let n = rows.len();
            let success = rows.iter().filter(|(_, a)| a.success).count();
            let mut seeds: Vec<u32> = rows.iter().map(|(s, _)| *s).collect();
            seeds.sort_unstable();
            seeds.dedup();
            let per_seed: Vec<f64> = seeds
                .iter()
                .map(|s| {
                    let of: Vec<_> = rows.iter().filter(|(k, _)| k == s).collect();
                    of.iter().filter(|(_, a)| a.success).count() as f64 / of.len() as f64
                })
                .collect();
            let mean = per_seed.iter().sum::<f64>() / per_seed.len() as f64;
            let sd = if per_seed.len() > 1 {
                (per_seed.iter().map(|v| (v - mean).powi(2)).sum::<f64>()
                    / (per_seed.len() - 1) as f64)
                    .sqrt()
            } else {
                0.0
            };
            let count = |o: Outcome| rows.iter().filter(|(_, a)| a.outcome_kind == o).count();
            let mut dist: Vec<f64> = rows
                .iter()
                .filter(|(_, a)| a.outcome_kind == Outcome::Landed)
                .map(|(_, a)| a.distance_to_goal as f64)
                .collect();
            dist.sort_by(|a, b| a.total_cmp(b));
            let (lo, hi) = wilson(success, n);
            let feasible = rows.iter().filter(|(_, a)| a.feasible()).count();
            let success_feasible = rows
                .iter()
                .filter(|(_, a)| a.feasible() && a.success)
                .count();
            let (flo, fhi) = wilson(success_feasible, feasible);
            let regrets: Vec<f64> = rows
                .iter()
                .filter_map(|(_, a)| a.feasibility.and_then(|f| f.regret))
                .map(f64::from)
                .collect();
            let any_feasible = rows
                .iter()
                .filter(|(_, a)| a.feasibility.is_none_or(|f| f.any_reachable))
                .count();
            Some(EvalRow {
                condition: cond,
                controller: ctrl,
                seeds: seeds.len(),
                n,
                success,
                rate: success as f64 / n as f64,
                wilson_lo: lo,
                wilson_hi: hi,
                seed_mean: mean,
                seed_sd: sd,
                landed_rate: count(Outcome::Landed) as f64 / n as f64,
                tree: count(Outcome::Crashed(CrashCause::Tree)),
                water: count(Outcome::Crashed(CrashCause::Water)),
                damage: count(Outcome::Crashed(CrashCause::Damage)),
                out_of_bounds: count(Outcome::OutOfBounds),
                timeout: count(Outcome::TimedOut),
                controller_failure: count(Outcome::ControllerFailure),
                dist_median_m: quantile(&dist, 0.5),
                dist_p90_m: quantile(&dist, 0.9),
                feasible,
                success_feasible,
                rate_feasible: (feasible > 0).then(|| success_feasible as f64 / feasible as f64),
                wilson_lo_feasible: (feasible > 0).then_some(flo),
                wilson_hi_feasible: (feasible > 0).then_some(fhi),
                any_feasible,
                regret_mean: (!regrets.is_empty())
                    .then(|| regrets.iter().sum::<f64>() / regrets.len() as f64),
            })
        })
        .collect()
}

fn f4(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v:.4}"))
}

/// The rows as CSV (`summary.csv`).
pub fn summary_csv(rows: &[EvalRow]) -> String {
    let mut s = String::from(
        "condition,controller,seeds,n,success,rate,wilson_lo,wilson_hi,seed_mean,seed_sd,landed_rate,tree,water,damage,out_of_bounds,timeout,controller_failure,dist_median_m,dist_p90_m,feasible,success_feasible,rate_feasible,wilson_lo_feasible,wilson_hi_feasible,any_feasible,regret_mean\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.condition,
            r.controller,
            r.seeds,
            r.n,
            r.success,
            r.rate,
            r.wilson_lo,
            r.wilson_hi,
            r.seed_mean,
            r.seed_sd,
            r.landed_rate,
            r.tree,
            r.water,
            r.damage,
            r.out_of_bounds,
            r.timeout,
            r.controller_failure,
            r.dist_median_m.map_or(String::new(), |v| format!("{v:.1}")),
            r.dist_p90_m.map_or(String::new(), |v| format!("{v:.1}")),
            r.feasible,
            r.success_feasible,
            f4(r.rate_feasible),
            f4(r.wilson_lo_feasible),
            f4(r.wilson_hi_feasible),
            r.any_feasible,
            f4(r.regret_mean)
        );
    }
    s
}

/// The rows as a fixed-width table.
pub fn table(rows: &[EvalRow]) -> String {
    let mut s = format!(
        "{:<14} {:<10} {:>5} {:>7} {:>15} {:>13} {:>7} {:>5} {:>5} {:>6} {:>4} {:>5} {:>4} {:>8} {:>8} {:>5} {:>8}\n",
        "condition",
        "controller",
        "n",
        "success",
        "95% Wilson",
        "seeds m±sd",
        "landed",
        "tree",
        "water",
        "damage",
        "oob",
        "tmout",
        "fail",
        "d_med_m",
        "d_p90_m",
        "feas",
        "succ|f"
    );
    for r in rows {
        s += &format!(
            "{:<14} {:<10} {:>5} {:>6.1}% {:>6.1}–{:>5.1}% {:>6.1}±{:>4.1}% {:>6.1}% {:>5} {:>5} {:>6} {:>4} {:>5} {:>4} {} {} {:>5} {:>7}\n",
            r.condition,
            r.controller,
            r.n,
            100.0 * r.rate,
            100.0 * r.wilson_lo,
            100.0 * r.wilson_hi,
            100.0 * r.seed_mean,
            100.0 * r.seed_sd,
            100.0 * r.landed_rate,
            r.tree,
            r.water,
            r.damage,
            r.out_of_bounds,
            r.timeout,
            r.controller_failure,
            opt(r.dist_median_m, 8),
            opt(r.dist_p90_m, 8),
            r.feasible,
            r.rate_feasible
                .map_or("-".to_string(), |v| format!("{:.1}%", 100.0 * v))
        );
    }
    s
}

/// Success rates as grouped bars (condition groups, controller colours) with the Wilson
/// interval as error bars, PNG bytes.
pub fn chart(title: &str, rows: &[EvalRow]) -> Result<Vec<u8>, String> {
    let bars: Vec<Bar> = rows
        .iter()
        .map(|r| Bar {
            group: r.condition.clone(),
            series: r.controller.clone(),
            value: r.rate,
            lo: r.wilson_lo,
            hi: r.wilson_hi,
        })
        .collect();
    crate::plot::bar_chart(title, "success rate (95% Wilson interval)", &bars)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_textbook_values() {
        // 8 of 10: (0.4902, 0.9433); 0 of 20: (0, 0.1611).
        let (lo, hi) = wilson(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson(0, 20);
        assert!(lo == 0.0 && (hi - 0.1611).abs() < 1e-3, "{hi}");
    }

    #[test]
    fn quantiles_interpolate() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.5), Some(3.0));
        assert!((quantile(&v, 0.9).expect("q") - 4.6).abs() < 1e-12);
        assert_eq!(quantile(&[], 0.5), None);
    }
}
