//! `dmio eval`: the metrics of spec §19 for one pair against its ground truth, or for a whole
//! benchmark split laid out as the official download (`--dataset`, `--root`).

use super::common::{
    check_downscale, downscale_pair, read_pair, size_of, CliError, Factor, Model, ModelArgs,
    RunClock,
};
use super::infer::{choose_downscale, describe, restore_size, run_network, OutputArgs, Reduction};
use super::pipeline::Stage;
use super::progress::Progress;
use crate::eval::downscale::{centre_samples, downscale_ground_truth};
use crate::eval::metrics::format_table;
use crate::eval::{Counts, Metrics, Protocol};
use crate::io::datasets::{list_samples, Dataset, Sample};
use crate::io::{read_disparity, read_mask, GroundTruth, GtFormat};
use crate::tensor::Tensor;
use clap::Args;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// `dmio eval`: either `--left --right --gt` (one pair) or `--dataset --root` (a split).
#[derive(Args, Debug, Clone)]
pub struct EvalArgs {
    /// Left image (one-pair mode).
    #[arg(long, value_name = "L")]
    pub left: Option<PathBuf>,
    /// Right image (one-pair mode).
    #[arg(long, value_name = "R")]
    pub right: Option<PathBuf>,
    /// Ground-truth disparity of the left view (one-pair mode).
    #[arg(long, value_name = "G")]
    pub gt: Option<PathBuf>,
    /// Ground-truth format: pfm (NaN/inf = invalid), png8 (value = disparity, 0 = invalid) or
    /// kitti16 (value/256, 0 = invalid). Default: pfm for a .pfm name, else by the PNG's bit
    /// depth.
    #[arg(long, value_name = "FORMAT")]
    pub gt_format: Option<String>,
    /// Non-occlusion mask (one-pair mode): only pixels where it is 255 count.
    #[arg(long, value_name = "M")]
    pub mask: Option<PathBuf>,
    /// One-pair mode: run at 1/K of the size (images by a K×K box filter; the ground truth and
    /// mask take each block's centre pixel, disparities divided by K). The metrics are in
    /// reduced-size pixels. `auto`: as `dmio infer --downscale auto` picks K.
    #[arg(long, value_name = "K|auto", default_value = "1")]
    pub downscale: Factor,
    /// With --downscale (one-pair mode): bring the disparity back to the pair's own size, as
    /// `dmio infer --keep-size` does, and measure it against the full-size ground truth.
    #[arg(long)]
    pub keep_size: bool,
    /// Evaluate a whole split: middlebury, eth3d, kitti2012, kitti2015 or sceneflow.
    #[arg(long, value_name = "NAME")]
    pub dataset: Option<String>,
    /// The dataset's root folder (as the official download unpacks).
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
    /// The split (default: sceneflow TEST, middlebury trainingH, the training split otherwise).
    #[arg(long, value_name = "SPLIT")]
    pub split: Option<String>,
    /// With --dataset: also print one table row per image.
    #[arg(long)]
    pub per_image: bool,
    #[command(flatten)]
    /// The network options (checkpoint, preset, iterations, maximum disparity, upscale).
    pub model: ModelArgs,
    #[command(flatten)]
    /// Where the predicted disparity goes (`--out`, `--png16`, `--color`; one-pair mode only).
    pub output: OutputArgs,
}

/// The options that belong to the other mode, by name, if given.
fn given(pairs: &[(&'static str, bool)]) -> Option<&'static str> {
    pairs.iter().find(|(_, set)| *set).map(|(name, _)| *name)
}

/// Checks that the ground truth (or mask) at `path` has the images' size.
fn same_size(
    path: &Path,
    what: &str,
    found: (usize, usize),
    images: (usize, usize),
) -> Result<(), CliError> {
    match found == images {
        true => Ok(()),
        false => Err(CliError::input(format!(
            "{}: the {what} is {}x{} but the images are {}x{}",
            path.display(),
            found.1,
            found.0,
            images.1,
            images.0
        ))),
    }
}

/// One pair's inputs, read and checked.
struct Pair {
    left: Tensor<f32>,
    right: Tensor<f32>,
    gt: GroundTruth,
    gt_format: GtFormat,
    mask: Option<Tensor<f32>>,
}

/// Reads a pair, its ground truth and optional mask, checking every size.
fn read_sample(
    left: &Path,
    right: &Path,
    gt: &Path,
    format: Option<GtFormat>,
    mask: Option<&Path>,
) -> Result<Pair, CliError> {
    let (l, r) = read_pair(left, right)?;
    let images = size_of(&l);
    let format = match format {
        Some(f) => f,
        None => GtFormat::detect(gt)?,
    };
    let truth = read_disparity(gt, format)?;
    same_size(gt, "ground truth", truth.size(), images)?;
    let mask = match mask {
        Some(m) => {
            let t = read_mask(m)?;
            same_size(m, "mask", size_of(&t), images)?;
            Some(t)
        }
        None => None,
    };
    Ok(Pair {
        left: l,
        right: r,
        gt: truth,
        gt_format: format,
        mask,
    })
}

/// A pair read by [`read_sample`] reduced `k` times: the images by a `k × k` box filter
/// ([`downscale_pair`]; `left` names the left image in its errors), the ground truth and mask
/// by their blocks' centre pixels, disparities divided by `k`.
fn downscale_sample(pair: Pair, k: usize, left: &Path) -> Result<Pair, CliError> {
    let (l, r) = downscale_pair((pair.left, pair.right), k, left)?;
    let (gt, mask) = match k {
        1 => (pair.gt, pair.mask),
        k => {
            let (disp, valid) = downscale_ground_truth(&pair.gt.disp, &pair.gt.valid, k);
            (
                GroundTruth { disp, valid },
                pair.mask.map(|m| centre_samples(&m, k)),
            )
        }
    };
    Ok(Pair {
        left: l,
        right: r,
        gt,
        mask,
        ..pair
    })
}

/// A pair with its images reduced by `--downscale k` and its ground truth and mask as they are
/// (`--keep-size`: the answer is brought back to their size).
fn downscale_images(pair: Pair, k: usize, left: &Path) -> Result<Pair, CliError> {
    let (l, r) = downscale_pair((pair.left, pair.right), k, left)?;
    Ok(Pair {
        left: l,
        right: r,
        ..pair
    })
}

/// The counts of `pred` against a pair's ground truth under `protocol`.
fn counts(protocol: &Protocol, pred: &Tensor<f32>, pair: &Pair) -> Counts {
    let valid = protocol.valid(&pair.gt, pair.mask.as_ref());
    Counts::of(pred.data(), pair.gt.disp.data(), &valid)
}

/// The metrics as JSON fields merged into `base`.
fn with_metrics(mut base: Value, metrics: &Metrics) -> Value {
    if let (Value::Object(b), Value::Object(m)) = (&mut base, metrics.to_json()) {
        b.extend(m);
    }
    base
}

/// Prints the table and the JSON line.
/// A `--downscale` or `--upscale` setting in the JSON summary: the factor, or `"auto"`.
fn factor_json(factor: Factor) -> Value {
    match factor {
        Factor::Fixed(k) => json!(k),
        Factor::Auto => json!("auto"),
    }
}

fn report(rows: &[(String, Metrics)], json: Value) {
    print!("{}", format_table(rows));
    println!("{json}");
}

/// `dmio eval`.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let mut clock = RunClock::new();
    args.model.check()?;
    check_downscale(args.downscale)?;
    let format = match &args.gt_format {
        Some(f) => Some(
            f.parse::<GtFormat>()
                .map_err(|e| CliError::input(format!("--gt-format: {e}")))?,
        ),
        None => None,
    };
    match &args.dataset {
        Some(name) => {
            let dataset: Dataset = name
                .parse()
                .map_err(|e| CliError::input(format!("--dataset: {e}")))?;
            let other = given(&[
                ("--left", args.left.is_some()),
                ("--right", args.right.is_some()),
                ("--gt", args.gt.is_some()),
                ("--gt-format", format.is_some()),
                ("--mask", args.mask.is_some()),
                ("--out", args.output.out.is_some()),
                ("--png16", args.output.png16.is_some()),
                ("--color", args.output.color.is_some()),
                ("--downscale", args.downscale != Factor::Fixed(1)),
                ("--keep-size", args.keep_size),
            ]);
            if let Some(opt) = other {
                return Err(CliError::input(format!(
                    "{opt} is for one pair; it cannot be used with --dataset"
                )));
            }
            let root = args
                .root
                .as_ref()
                .ok_or_else(|| CliError::input("--dataset needs --root DIR"))?;
            run_dataset(args, dataset, root, &mut clock)
        }
        None => {
            if let Some(opt) = given(&[
                ("--root", args.root.is_some()),
                ("--split", args.split.is_some()),
                ("--per-image", args.per_image),
            ]) {
                return Err(CliError::input(format!("{opt} needs --dataset")));
            }
            let need = |p: &Option<PathBuf>, name: &str| {
                p.clone().ok_or_else(|| {
                    CliError::input(format!(
                        "{name} is missing: give --left L --right R --gt G, or --dataset NAME --root DIR"
                    ))
                })
            };
            let (l, r, g) = (
                need(&args.left, "--left")?,
                need(&args.right, "--right")?,
                need(&args.gt, "--gt")?,
            );
            args.output.check()?;
            let pair = read_sample(&l, &r, &g, format, args.mask.as_deref())?;
            let model = args.model.load()?;
            let mut progress = Progress::new(Stage::count(model.iters), args.model.quiet);
            let reduction = match args.downscale {
                Factor::Fixed(k) => Reduction::fixed(k),
                Factor::Auto => {
                    choose_downscale(&model, (&pair.left, &pair.right), &progress, &mut clock, &l)?
                }
            };
            let k = reduction.k;
            let size = size_of(&pair.left);
            let pair = match args.keep_size {
                true => downscale_images(pair, k, &l)?,
                false => downscale_sample(pair, k, &l)?,
            };
            let views = (&pair.left, &pair.right);
            let (pred, used, depth) =
                run_network(&model, views, Some(reduction), &progress, "", &mut clock)?;
            let pred = restore_size(pred, k, size, args.keep_size);
            progress.finish();
            let protocol = Protocol::of(None);
            let metrics = counts(&protocol, &pred, &pair).metrics();
            println!("{}", describe(&pred));
            for line in args.output.write(&pred)? {
                println!("{line}");
            }
            let label = match args.mask {
                Some(_) => "non-occluded",
                None => "valid",
            };
            let base = json!({
                "left": l.display().to_string(),
                "right": r.display().to_string(),
                "gt": g.display().to_string(),
                "gt_format": pair.gt_format.to_string(),
                "mask": args.mask.as_ref().map(|m| m.display().to_string()),
                "iters": model.iters,
                "downscale": factor_json(args.downscale),
                "downscale_used": k,
                "keep_size": args.keep_size,
                "upscale": factor_json(model.upscale),
                "upscale_used": used,
                "depth_used": depth,
                "ensemble": model.ensemble,
                "seconds": clock.total(),
            });
            report(
                &[(label.to_string(), metrics)],
                with_metrics(base, &metrics),
            );
            eprintln!("{}", clock.summary("eval"));
            Ok(())
        }
    }
}

/// `dmio eval --dataset`: every sample of the split, aggregated as the benchmark does.
fn run_dataset(
    args: &EvalArgs,
    dataset: Dataset,
    root: &Path,
    clock: &mut RunClock,
) -> Result<(), CliError> {
    let split = dataset
        .split_name(args.split.as_deref().unwrap_or(dataset.default_split()))
        .map_err(|e| CliError::input(format!("--split: {e}")))?;
    let samples = list_samples(dataset, split, root)?;
    let model: Model = args.model.load()?;
    let protocol = Protocol::of(Some(dataset));
    let steps = samples.len() as u64 * Stage::count(model.iters);
    let mut progress = Progress::new(steps, args.model.quiet);
    let mut per_image: Vec<(String, Counts)> = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let Sample {
            left,
            right,
            gt,
            gt_format,
            mask,
            name,
        } = s;
        let pair = read_sample(left, right, gt, Some(*gt_format), mask.as_deref())?;
        let prefix = format!("[{}/{}] {name}: ", i + 1, samples.len());
        let (pred, _, _) = run_network(
            &model,
            (&pair.left, &pair.right),
            None,
            &progress,
            &prefix,
            clock,
        )
        .map_err(|e| CliError::input(format!("{name}: {e}")))?;
        per_image.push((name.clone(), counts(&protocol, &pred, &pair)));
    }
    progress.finish();
    let all: Vec<Counts> = per_image.iter().map(|(_, c)| *c).collect();
    let total = protocol.aggregate(&all);
    let mut rows: Vec<(String, Metrics)> = Vec::new();
    if args.per_image {
        rows.extend(per_image.iter().map(|(n, c)| (n.clone(), c.metrics())));
    }
    rows.push((
        format!("{dataset} {split} ({} images)", samples.len()),
        total,
    ));
    let base = json!({
        "dataset": dataset.to_string(),
        "split": split,
        "root": root.display().to_string(),
        "images": samples.len(),
        "iters": model.iters,
        "epe_aggregation": protocol.epe.name(),
        "outlier_aggregation": protocol.outliers.name(),
        "headline": protocol.headline(),
        "seconds": clock.total(),
    });
    report(&rows, with_metrics(base, &total));
    eprintln!("{}", clock.summary("eval"));
    Ok(())
}
