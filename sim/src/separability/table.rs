//! The report as readable tables (the `separability` binary prints this).

use super::report::{PairSeparation, SeparabilityReport, Summary};
use crate::terrain::TerrainType;
use std::fmt::{self, Display, Formatter};

impl Display for SeparabilityReport {
    fn fmt(&self, f: &mut Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} samples per (terrain, action, heading sector); hold {} s, cell {} m, δ = {}",
            self.samples_per_key, self.hold_s, self.cell_m, self.delta
        )?;
        writeln!(
            f,
            "C: Chernoff information per sample, nats. n = ln(1/δ)/C: samples per state.\n\
             best: the best single action (max over a of C_a); rnd: a uniformly random action."
        )?;
        self.separation_table(
            f,
            "Per heading sector, the worst of the 4 (a model T_k(a, h))",
            |p| &p.worst_sector,
        )?;
        self.separation_table(f, "Pooled over heading sectors (a model T_k(a))", |p| {
            &p.pooled.summary
        })?;
        writeln!(
            f,
            "\nMotion per terrain and action, sectors pooled: mean ± std; stay and saturated \
             fractions of the RAM outcome"
        )?;
        writeln!(
            f,
            "{:8} {:14} {:>16} {:>16} {:>16} {:>5} {:>5}",
            "terrain", "action (A, φ)", "Δforward m", "Δlateral m", "Δθ rad", "stay", "sat"
        )?;
        for t in &self.terrains {
            for (a, m) in t.actions.iter().enumerate() {
                let c = |i: usize| format!("{:+.3} ± {:.3}", m.mean[i], m.std[i]);
                writeln!(
                    f,
                    "{:8} {:14} {:>16} {:>16} {:>16} {:>5.2} {:>5.2}",
                    name(t.terrain),
                    format!(
                        "{a} ({:.1}, {:+.1})",
                        m.primitive.amplitude, m.primitive.offset
                    ),
                    c(0),
                    c(1),
                    c(2),
                    m.stay_fraction,
                    m.saturated_fraction
                )?;
            }
        }
        let walls: Vec<String> = self
            .terrains
            .iter()
            .map(|t| format!("{} {}", name(t.terrain), t.wall_touching_excluded))
            .collect();
        writeln!(f, "wall-touching samples excluded: {}", walls.join(", "))
    }
}

const BEST_RND: &str = "   best     rnd";

impl SeparabilityReport {
    /// One row per pair and per noise floor, of the summary `view` picks.
    fn separation_table(
        &self,
        f: &mut Formatter<'_>,
        title: &str,
        view: fn(&PairSeparation) -> &Summary,
    ) -> fmt::Result {
        writeln!(f, "\n{title}:")?;
        writeln!(
            f,
            "{:16} {:>15} {:>15} {:>15} | {:>15} {:>15} | {:>13}",
            "",
            "C continuous",
            "C diagonal",
            "C categorical",
            "n continuous",
            "n categorical",
            "C cont/cat"
        )?;
        writeln!(
            f,
            "{:16} {} {} {} | {} {} | {:>6} {:>6}",
            "pair", BEST_RND, BEST_RND, BEST_RND, BEST_RND, BEST_RND, "best", "rnd"
        )?;
        for p in &self.pairs {
            pair_row(f, &pair_name(p.terrains), view(p))?;
        }
        writeln!(f, "noise floor (a terrain's two half samples):")?;
        for p in &self.noise_floor {
            pair_row(f, &format!("{} halves", name(p.terrains[0])), view(p))?;
        }
        Ok(())
    }
}

fn pair_row(f: &mut Formatter<'_>, label: &str, s: &Summary) -> fmt::Result {
    let ratio = |c: f64, k: f64| num(c / k);
    writeln!(
        f,
        "{label:16} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7} {:>7} | {:>6} {:>6}",
        num(s.best_action.continuous),
        num(s.random_action.continuous),
        num(s.best_action.continuous_diagonal),
        num(s.random_action.continuous_diagonal),
        num(s.best_action.categorical),
        num(s.random_action.categorical),
        num(s.samples_best_action.continuous),
        num(s.samples_random_action.continuous),
        num(s.samples_best_action.categorical),
        num(s.samples_random_action.categorical),
        ratio(s.best_action.continuous, s.best_action.categorical),
        ratio(s.random_action.continuous, s.random_action.categorical),
    )
}

/// Three significant digits, at most three decimals.
fn num(x: f64) -> String {
    match x.abs() {
        a if a.is_nan() => "nan".into(),
        a if a.is_infinite() => "inf".into(),
        a if a >= 100.0 => format!("{x:.0}"),
        a if a >= 10.0 => format!("{x:.1}"),
        a if a >= 1.0 => format!("{x:.2}"),
        _ => format!("{x:.3}"),
    }
}

fn name(t: TerrainType) -> String {
    format!("{t:?}").to_lowercase()
}

fn pair_name([a, b]: [TerrainType; 2]) -> String {
    format!("{}-{}", name(a), name(b))
}
