//! Learning curves (mean return of recent episodes against env steps) from training
//! directories (`pofd plot`). Runs whose configs differ only in the seed
//! are one curve: the mean over seeds with a band from the lowest to the highest seed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use pofd_learner::{IterationMetrics, TrainConfig};

use crate::error::{Error, Result, Within};

/// What to plot, and where.
#[derive(Debug, Clone)]
pub struct Plot {
    /// Training directories (each with config.toml and metrics.jsonl).
    pub dirs: Vec<PathBuf>,
    /// The PNG file to write.
    pub png: PathBuf,
    /// The sparse return instead of the dense one.
    pub sparse: bool,
    /// The title (default: "return" or "sparse return").
    pub title: Option<String>,
}

struct Run {
    config: TrainConfig,
    points: Vec<(f64, f64)>,
}

fn load(dir: &Path, sparse: bool) -> Result<Run> {
    let config_text = std::fs::read_to_string(dir.join("config.toml")).within(|| {
        format!(
            "{}: no config.toml (not a training directory?)",
            dir.display()
        )
    })?;
    let config =
        TrainConfig::from_toml(&config_text).within(|| format!("{}/config.toml", dir.display()))?;
    let metrics = std::fs::read_to_string(dir.join("metrics.jsonl"))
        .within(|| format!("{}: no metrics.jsonl", dir.display()))?;
    let mut points = Vec::new();
    for (i, line) in metrics.lines().enumerate() {
        let m: IterationMetrics = serde_json::from_str(line)
            .within(|| format!("{}/metrics.jsonl line {}", dir.display(), i + 1))?;
        let y = if sparse {
            m.mean_sparse_return
        } else {
            m.mean_return
        };
        if let Some(y) = y {
            points.push((m.env_steps as f64, y));
        }
    }
    if points.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no finished episodes to plot",
            dir.display()
        )));
    }
    Ok(Run { config, points })
}

/// A curve: x, mean, low, high (a band is drawn where low and high differ).
pub(crate) struct Curve {
    pub(crate) label: String,
    pub(crate) points: Vec<(f64, f64, f64, f64)>,
}

/// A chart's title and axis names.
pub(crate) struct Axes<'a> {
    pub(crate) title: &'a str,
    pub(crate) x: &'a str,
    pub(crate) y: &'a str,
    /// Where the legend goes: out of the curves' way.
    pub(crate) legend: SeriesLabelPosition,
}

fn group(runs: Vec<(PathBuf, Run)>) -> Vec<Curve> {
    let mut groups: BTreeMap<String, Vec<(PathBuf, Run)>> = BTreeMap::new();
    for (dir, run) in runs {
        let mut key = run.config.clone();
        key.seed = 0;
        groups
            .entry(toml::to_string(&key).unwrap_or_default())
            .or_default()
            .push((dir, run));
    }
    groups
        .into_values()
        .map(|members| {
            let c = &members[0].1.config;
            let what = format!(
                "{} {}{}",
                c.env,
                c.algo,
                c.sparse
                    .as_ref()
                    .map(|s| format!(" sparse {s}"))
                    .unwrap_or_default()
            );
            let label = if members.len() == 1 {
                format!("{what} ({})", members[0].0.display())
            } else {
                format!("{what}, {} seeds", members.len())
            };
            let points = merge(
                &members
                    .iter()
                    .map(|(_, r)| &r.points[..])
                    .collect::<Vec<_>>(),
            );
            Curve { label, points }
        })
        .collect()
}

/// The seeds' points as one curve (x, mean, lowest, highest). An iteration without a finished
/// episode has no return, and seeds miss different iterations, so at each step a seed counts
/// with its last return up to it; the curve spans the steps where every seed has one.
fn merge(seeds: &[&[(f64, f64)]]) -> Vec<(f64, f64, f64, f64)> {
    let first = seeds
        .iter()
        .map(|s| s[0].0)
        .fold(f64::NEG_INFINITY, f64::max);
    let last = seeds
        .iter()
        .map(|s| s[s.len() - 1].0)
        .fold(f64::INFINITY, f64::min);
    let mut steps: Vec<f64> = seeds
        .iter()
        .flat_map(|s| s.iter().map(|p| p.0))
        .filter(|&x| first <= x && x <= last)
        .collect();
    steps.sort_by(f64::total_cmp);
    steps.dedup();
    let mut at = vec![0; seeds.len()];
    steps
        .into_iter()
        .map(|x| {
            let ys: Vec<f64> = seeds
                .iter()
                .zip(&mut at)
                .map(|(s, i)| {
                    while *i + 1 < s.len() && s[*i + 1].0 <= x {
                        *i += 1;
                    }
                    s[*i].1
                })
                .collect();
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (x, mean, lo, hi)
        })
        .collect()
}

/// The learning curve of one run directory.
pub fn curve(dir: &Path, png: &Path, title: &str) -> Result<()> {
    draw(&Plot {
        dirs: vec![dir.to_path_buf()],
        png: png.to_path_buf(),
        sparse: false,
        title: Some(title.to_string()),
    })
}

/// Draws the runs' curves into `args.png`.
pub fn draw(args: &Plot) -> Result<()> {
    chart(args).map_err(DrawError::into_lab)
}

/// Plotters' errors are generic over the backend: they become text here.
enum DrawError {
    Lab(Error),
    Draw(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> DrawError {
        DrawError::Draw(e.to_string())
    }
}

impl DrawError {
    fn into_lab(self) -> Error {
        match self {
            DrawError::Lab(e) => e,
            DrawError::Draw(e) => Error::Plot(e),
        }
    }
}

impl From<Error> for DrawError {
    fn from(e: Error) -> DrawError {
        DrawError::Lab(e)
    }
}

fn chart(args: &Plot) -> Result<(), DrawError> {
    let runs = args
        .dirs
        .iter()
        .map(|d| load(d, args.sparse).map(|r| (d.clone(), r)))
        .collect::<Result<Vec<_>>>()?;
    let curves = group(runs);
    let title = args.title.clone().unwrap_or_else(|| {
        if args.sparse {
            "sparse return"
        } else {
            "return"
        }
        .to_string()
    });
    let axes = Axes {
        title: &title,
        x: "env steps",
        y: if args.sparse {
            "mean sparse return"
        } else {
            "mean return"
        },
        legend: SeriesLabelPosition::LowerRight,
    };
    curves_chart(&args.png, &axes, &curves)
}

/// Draws `curves` into `png`.
pub(crate) fn draw_curves(png: &Path, axes: &Axes, curves: &[Curve]) -> Result<()> {
    curves_chart(png, axes, curves).map_err(DrawError::into_lab)
}

fn curves_chart(png: &Path, axes: &Axes, curves: &[Curve]) -> Result<(), DrawError> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
        .map_err(|_| DrawError::Draw("cannot load the embedded font".into()))?;
    let (mut x_max, mut y_min, mut y_max) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for c in curves {
        for &(x, _, lo, hi) in &c.points {
            x_max = x_max.max(x);
            y_min = y_min.min(lo);
            y_max = y_max.max(hi);
        }
    }
    let pad = ((y_max - y_min) * 0.05).max(1e-3);
    let root = BitMapBackend::new(png, (1000, 640)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(axes.title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x_max, (y_min - pad)..(y_max + pad))?;
    chart
        .configure_mesh()
        .x_desc(axes.x)
        .y_desc(axes.y)
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, c) in curves.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        if c.points.iter().any(|p| p.2 != p.3) {
            let band: Vec<(f64, f64)> = c
                .points
                .iter()
                .map(|p| (p.0, p.3))
                .chain(c.points.iter().rev().map(|p| (p.0, p.2)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.2).filled())))?;
        }
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.1)),
                color.stroke_width(2),
            ))?
            .label(c.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(axes.legend.clone())
        .draw()?;
    root.present()
        .map_err(|e| DrawError::Draw(format!("cannot write {}: {e}", png.display())))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::merge;

    #[test]
    fn seeds_missing_different_iterations_are_merged_by_env_step() {
        // Seed a has no finished episode at step 2, seed b none at step 3; b's run is shorter.
        let a = [(1.0, 10.0), (3.0, 30.0), (4.0, 40.0), (5.0, 50.0)];
        let b = [(1.0, 20.0), (2.0, 40.0), (4.0, 60.0)];
        let curve = merge(&[&a, &b]);
        assert_eq!(
            curve,
            vec![
                (1.0, 15.0, 10.0, 20.0),
                (2.0, 25.0, 10.0, 40.0),
                (3.0, 35.0, 30.0, 40.0),
                (4.0, 50.0, 40.0, 60.0),
            ]
        );
    }

    #[test]
    fn the_curve_starts_where_every_seed_has_a_return() {
        let a = [(1.0, 1.0), (2.0, 2.0)];
        let b = [(2.0, 4.0)];
        assert_eq!(merge(&[&a, &b]), vec![(2.0, 3.0, 2.0, 4.0)]);
    }
}
