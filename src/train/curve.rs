//! The learning curve: `train.csv` (one row per step), `val.csv` (one row per validation set and
//! validation) and `curve.png`, a plot of both. Rows are appended and flushed as they happen;
//! when a run resumes, rows past its checkpoint are dropped, so a killed run's curve never has a
//! step twice.

use super::trainer::StepStats;
use super::TrainError;
use plotters::prelude::*;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

const TRAIN_HEADER: &str = "step,loss,epe,lr,grad_norm,seconds";
const VAL_HEADER: &str = "step,set,epe,bad2";
/// The font the plot labels are drawn with (DejaVu Sans, assets/fonts/README.md).
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// One validation result: after `step` steps, on `set`.
#[derive(Clone, Debug, PartialEq)]
pub struct Validation {
    /// Optimiser steps done when the set was scored (0: before the first step).
    pub step: u64,
    /// The validation set's name (e.g. `procedural`, `aloe/4`).
    pub set: String,
    /// End-point error in pixels, the mean over every valid pixel of the set.
    pub epe: f64,
    /// Percentage of valid pixels with error > 2 px.
    pub bad2: f64,
}

/// The two CSV files of a run's output folder.
pub struct Curve {
    train: File,
    val: File,
    dir: PathBuf,
}

fn output_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Output(format!("{}: {e}", path.display()))
}

/// Opens `path` for appending after keeping only its header and the rows whose first field (the
/// step) `keep` accepts; creates it with `header` if it does not exist.
fn open_trimmed(path: &Path, header: &str, keep: impl Fn(u64) -> bool) -> Result<File, TrainError> {
    let mut lines = vec![header.to_string()];
    if path.exists() {
        let file = File::open(path).map_err(|e| output_error(path, e))?;
        for line in BufReader::new(file).lines().skip(1) {
            let line = line.map_err(|e| output_error(path, e))?;
            let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
            if step.is_some_and(&keep) {
                lines.push(line);
            }
        }
    }
    let mut file = File::create(path).map_err(|e| output_error(path, e))?;
    writeln!(file, "{}", lines.join("\n")).map_err(|e| output_error(path, e))?;
    file.sync_all().map_err(|e| output_error(path, e))?;
    OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| output_error(path, e))
}

impl Curve {
    /// The curve of a run in `dir` that has done `steps_done` steps: earlier rows are kept,
    /// later ones (written after the last checkpoint of a killed run) dropped.
    pub fn open(dir: &Path, steps_done: u64) -> Result<Self, TrainError> {
        Ok(Self {
            train: open_trimmed(&dir.join("train.csv"), TRAIN_HEADER, |s| s < steps_done)?,
            val: open_trimmed(&dir.join("val.csv"), VAL_HEADER, |s| s <= steps_done)?,
            dir: dir.to_path_buf(),
        })
    }

    /// Appends one training step.
    pub fn step(&mut self, s: &StepStats, seconds: f64) -> Result<(), TrainError> {
        let row = format!(
            "{},{},{},{},{},{seconds:.3}",
            s.step, s.loss, s.epe, s.lr, s.grad_norm
        );
        writeln!(self.train, "{row}").map_err(|e| output_error(&self.dir.join("train.csv"), e))
    }

    /// Appends one validation result.
    pub fn validation(&mut self, v: &Validation) -> Result<(), TrainError> {
        let row = format!("{},{},{},{}", v.step, v.set, v.epe, v.bad2);
        writeln!(self.val, "{row}").map_err(|e| output_error(&self.dir.join("val.csv"), e))
    }

    /// Makes the rows so far durable (called before each checkpoint).
    pub fn sync(&mut self) -> Result<(), TrainError> {
        for (f, name) in [(&self.train, "train.csv"), (&self.val, "val.csv")] {
            f.sync_all()
                .map_err(|e| output_error(&self.dir.join(name), e))?;
        }
        Ok(())
    }

    /// Redraws `curve.png` from the CSV files (atomically: drawn to a temporary file, renamed).
    pub fn plot(&self) -> Result<(), TrainError> {
        let train = read_rows(&self.dir.join("train.csv"))?;
        let val = read_rows(&self.dir.join("val.csv"))?;
        let path = self.dir.join("curve.png");
        let tmp = self
            .dir
            .join(format!(".curve.tmp-{}.png", std::process::id()));
        draw(&tmp, &train, &val).map_err(|e| output_error(&path, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| output_error(&path, e))
    }
}

/// The comma-separated fields of every row after the header.
fn read_rows(path: &Path) -> Result<Vec<Vec<String>>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| output_error(path, e))?;
    Ok(text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect())
}

/// A trailing moving average over `window` points (smooths the per-step training noise).
fn moving_average(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let mut sum = 0.0;
    points
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| {
            sum += y;
            if i >= window {
                sum -= points[i - window].1;
            }
            (x, sum / (i + 1).min(window) as f64)
        })
        .collect()
}

type DrawResult = Result<(), Box<dyn std::error::Error>>;

/// Loss on the left, EPE (training, smoothed, and each validation set) on the right.
fn draw(path: &Path, train: &[Vec<String>], val: &[Vec<String>]) -> DrawResult {
    // Registering the same font again is harmless; it fails only for a broken font file.
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| "the embedded font is unreadable")?;
    let column = |rows: &[Vec<String>], c: usize| -> Vec<(f64, f64)> {
        rows.iter()
            .filter_map(|r| Some((r.first()?.parse().ok()?, r.get(c)?.parse().ok()?)))
            .filter(|&(_, y): &(f64, f64)| y.is_finite() && y > 0.0)
            .collect()
    };
    let (loss, epe) = (column(train, 1), column(train, 2));
    let window = (loss.len() / 50).max(1);
    let val_steps = val.iter().filter_map(|r| r.first()?.parse::<f64>().ok());
    let last_step = loss
        .iter()
        .map(|p| p.0)
        .chain(val_steps)
        .fold(1.0, f64::max);
    let root = BitMapBackend::new(path, (1200, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(600);
    let top = |pts: &[(f64, f64)]| 1.05 * pts.iter().map(|p| p.1).fold(1e-3, f64::max);
    let mut chart = ChartBuilder::on(&left)
        .caption("training loss", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..last_step, 0.0..top(&loss))?;
    chart.configure_mesh().x_desc("step").draw()?;
    chart.draw_series(LineSeries::new(loss.clone(), RGBColor(180, 200, 230)))?;
    chart
        .draw_series(LineSeries::new(moving_average(&loss, window), BLUE))?
        .label(format!("loss ({window}-step mean)"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart.configure_series_labels().border_style(BLACK).draw()?;

    let sets: Vec<String> =
        val.iter()
            .filter_map(|r| r.get(1).cloned())
            .fold(Vec::new(), |mut v, s| {
                if !v.contains(&s) {
                    v.push(s);
                }
                v
            });
    let series: Vec<(String, Vec<(f64, f64)>)> = sets
        .iter()
        .map(|s| {
            let rows: Vec<Vec<String>> = val
                .iter()
                .filter(|r| r.get(1) == Some(s))
                .cloned()
                .collect();
            (format!("{s} EPE"), column(&rows, 2))
        })
        .collect();
    let all: Vec<(f64, f64)> = epe
        .iter()
        .chain(series.iter().flat_map(|s| &s.1))
        .copied()
        .collect();
    let mut chart = ChartBuilder::on(&right)
        .caption("end-point error (px)", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..last_step, 0.0..top(&all))?;
    chart.configure_mesh().x_desc("step").draw()?;
    chart
        .draw_series(LineSeries::new(moving_average(&epe, window), BLUE))?
        .label(format!("training batch ({window}-step mean)"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    for (i, (name, points)) in series.into_iter().enumerate() {
        let color = Palette99::pick(i + 1).to_rgba();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart.configure_series_labels().border_style(BLACK).draw()?;
    root.present()?;
    Ok(())
}
