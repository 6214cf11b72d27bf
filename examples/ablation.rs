//! The small-scale ablation of issue 8 (paper Tables 1–2): EPE and bad-2 of trained checkpoints
//! at N = 1, 2, 4, 8, 16, 32 update iterations, on a fixed set of procedural scenes (never
//! trained on: the validation seed) and on Aloe at quarter size.
//!
//! ```sh
//! cargo run --release --example ablation -- --out docs/ablation \
//!     dmio=runs/dmio/model.safetensors igev=runs/igev/model.safetensors
//! ```
//!
//! A path ending in `state.safetensors` is read as a training state (its network is used).
//!
//! Writes `ablation.csv` (model, set, iters, EPE, bad-2) and `ablation.png` (EPE against N, one
//! line per model, one panel per set) into `--out`, and the table as Markdown (`ablation.md`, also
//! printed).

use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::train::run::ValidationSet;
use dmio::train::state::load_state;
use dmio::train::validation::{aloe_set, procedural_set, score};
use plotters::prelude::*;
use std::error::Error;
use std::path::{Path, PathBuf};

const ITERS: [usize; 6] = [1, 2, 4, 8, 16, 32];
/// Procedural scenes at the generator's default 128×256 (larger than the 96×192 training crop).
const SCENES: usize = 16;
const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// One measured point.
struct Row {
    model: String,
    set: String,
    iters: usize,
    epe: f64,
    bad2: f64,
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: ablation --out DIR LABEL=model.safetensors...";
    let (out, models) = match args.split_first() {
        Some((flag, rest)) if flag == "--out" && rest.len() >= 2 => {
            (PathBuf::from(&rest[0]), &rest[1..])
        }
        _ => return Err(usage.into()),
    };
    let sets = validation_sets()?;
    let mut rows = Vec::new();
    for spec in models {
        let (label, path) = spec.split_once('=').ok_or(usage)?;
        let net = load(Path::new(path))?;
        net.set_training(false);
        for set in &sets {
            for n in ITERS {
                let (epe, bad2) = score(&net, set, n);
                eprintln!(
                    "{label} {} N={n}: EPE {epe:.3} px, bad-2 {bad2:.2} %",
                    set.name
                );
                rows.push(Row {
                    model: label.to_string(),
                    set: set.name.clone(),
                    iters: n,
                    epe,
                    bad2,
                });
            }
        }
    }
    std::fs::create_dir_all(&out)?;
    write_csv(&out.join("ablation.csv"), &rows)?;
    plot(&out.join("ablation.png"), &rows, &sets)?;
    let table = markdown(&rows, &sets);
    std::fs::write(out.join("ablation.md"), &table)?;
    print!("{table}");
    Ok(())
}

/// A model file, or the network of a training state (`*state.safetensors`, e.g. a snapshot of a
/// run at an earlier step).
fn load(path: &Path) -> Result<Dmio<f32>, Box<dyn Error>> {
    match path.to_string_lossy().ends_with("state.safetensors") {
        true => Ok(load_state(path)?.net),
        false => Ok(Dmio::<f32>::load(path, None)?),
    }
}

/// The procedural scenes of the validation seed and quarter-size Aloe.
fn validation_sets() -> Result<Vec<ValidationSet>, Box<dyn Error>> {
    let generator = SceneGenerator::new(SceneParams::default(), Photos::bundled()?)?;
    let aloe = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe");
    Ok(vec![
        procedural_set(&generator, SCENES),
        aloe_set(&aloe, 4)?,
    ])
}

fn write_csv(path: &Path, rows: &[Row]) -> std::io::Result<()> {
    let mut text = String::from("model,set,iters,epe,bad2\n");
    for r in rows {
        let model = csv_field(&r.model);
        text += &format!("{model},{},{},{},{}\n", r.set, r.iters, r.epe, r.bad2);
    }
    std::fs::write(path, text)
}

/// A CSV field, quoted (with inner quotes doubled) if it holds a comma, a quote or a newline.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// One row per model and set: EPE (bad-2 %) at each N.
fn markdown(rows: &[Row], sets: &[ValidationSet]) -> String {
    let mut text = String::from("| model | set |");
    for n in ITERS {
        text += &format!(" N = {n} |");
    }
    text += "\n|---|---|";
    text += &"---|".repeat(ITERS.len());
    text += "\n";
    for model in models(rows) {
        for set in sets {
            text += &format!("| {model} | {} |", set.name);
            for r in rows
                .iter()
                .filter(|r| r.model == model && r.set == set.name)
            {
                text += &format!(" {:.2} ({:.1} %) |", r.epe, r.bad2);
            }
            text += "\n";
        }
    }
    text
}

/// The model labels in order of first appearance.
fn models(rows: &[Row]) -> Vec<String> {
    rows.iter().fold(Vec::new(), |mut v, r| {
        if !v.contains(&r.model) {
            v.push(r.model.clone());
        }
        v
    })
}

/// EPE against N (log scale), one panel per set, one line per model.
fn plot(path: &Path, rows: &[Row], sets: &[ValidationSet]) -> Result<(), Box<dyn Error>> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| "the embedded font is unreadable")?;
    let root = BitMapBackend::new(path, (600 * sets.len() as u32, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (area, set) in root.split_evenly((1, sets.len())).iter().zip(sets) {
        let top = rows
            .iter()
            .filter(|r| r.set == set.name)
            .map(|r| r.epe)
            .fold(1.0, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}: EPE against N", set.name), ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.2..5.2, 0.0..1.05 * top)?;
        // x is log2 N, labelled with N.
        chart
            .configure_mesh()
            .x_labels(6)
            .x_label_formatter(&|v| format!("{}", 2f64.powf(*v).round()))
            .x_desc("update iterations N (log scale)")
            .y_desc("EPE (px)")
            .draw()?;
        for (model, colour) in models(rows).iter().zip(colours.iter().cycle()) {
            let points: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| &r.model == model && r.set == set.name)
                .map(|r| ((r.iters as f64).log2(), r.epe))
                .collect();
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
                .label(model.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], *colour));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        }
        chart.configure_series_labels().border_style(BLACK).draw()?;
    }
    root.present()?;
    Ok(())
}
