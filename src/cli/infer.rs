//! `dmio infer`: the disparity of one stereo pair, written as PFM, KITTI 16-bit PNG and/or a
//! colour-mapped PNG.

use super::common::{
    auto_downscale_bounds, check_downscale, check_outputs, downscale_pair, read_pair, size_of,
    CliError, Factor, Model, ModelArgs, RunClock, AUTO_SCALE,
};
use super::memory::check_memory;
use super::pipeline::{infer_staged, Stage};
use super::progress::Progress;
use crate::dmio::ensemble::ensembled;
use crate::dmio::rescale::{enlarge_disparity, resize_map, shrink_disparity};
use crate::io::colormap::write_color_png;
use crate::io::{write_kitti_png, write_pfm, IoError};
use crate::tensor::Tensor;
use clap::Args;
use std::path::{Path, PathBuf};

/// Where the disparity map goes (each optional).
#[derive(Args, Debug, Clone, Default)]
pub struct OutputArgs {
    /// Write the disparity as PFM (float; Middlebury/SceneFlow convention: bottom-to-top rows,
    /// little-endian, scale -1).
    #[arg(long, value_name = "D.pfm")]
    pub out: Option<PathBuf>,
    /// Write the disparity as a KITTI 16-bit PNG: round(256·d), 0 = invalid (d ≤ 0).
    #[arg(long, value_name = "D.png")]
    pub png16: Option<PathBuf>,
    /// Write a colour-mapped PNG (turbo over the map's own range, which is printed).
    #[arg(long, value_name = "D_color.png")]
    pub color: Option<PathBuf>,
}

impl OutputArgs {
    /// The paths given.
    pub fn paths(&self) -> Vec<&PathBuf> {
        [&self.out, &self.png16, &self.color]
            .into_iter()
            .flatten()
            .collect()
    }

    /// Checks every output path before any work (its folder must exist).
    pub fn check(&self) -> Result<(), CliError> {
        check_outputs(self.paths())
    }

    /// Writes the outputs, each atomically; if one fails, the ones this call wrote are removed
    /// again so that a failed run leaves no output. Returns one line per file written.
    pub fn write(&self, disp: &Tensor<f32>) -> Result<Vec<String>, CliError> {
        let write_one = |kind: usize, p: &Path| -> Result<String, IoError> {
            let shown = p.display();
            Ok(match kind {
                0 => {
                    write_pfm(p, disp)?;
                    format!("wrote {shown} (PFM)")
                }
                1 => {
                    write_kitti_png(p, disp)?;
                    format!("wrote {shown} (KITTI 16-bit PNG, 256·d)")
                }
                _ => {
                    let (lo, hi) = write_color_png(p, disp)?;
                    format!("wrote {shown} (turbo colour map: {lo:.2} px dark blue … {hi:.2} px dark red)")
                }
            })
        };
        let mut lines = Vec::new();
        let mut written: Vec<&Path> = Vec::new();
        for (kind, path) in [&self.out, &self.png16, &self.color]
            .into_iter()
            .enumerate()
        {
            let Some(path) = path else { continue };
            match write_one(kind, path) {
                Ok(line) => {
                    lines.push(line);
                    written.push(path);
                }
                Err(e) => {
                    for p in written {
                        let _ = std::fs::remove_file(p);
                    }
                    return Err(e.into());
                }
            }
        }
        Ok(lines)
    }
}

/// `dmio infer`.
#[derive(Args, Debug, Clone)]
pub struct InferArgs {
    /// Left image (PNG or JPEG; 8- or 16-bit; gray, RGB or RGBA).
    #[arg(long, value_name = "L")]
    pub left: PathBuf,
    /// Right image, the same size as the left.
    #[arg(long, value_name = "R")]
    pub right: PathBuf,
    /// Run at 1/K of the size: both images reduced by a K×K box filter. The outputs have the
    /// reduced size, and their disparities are in its pixels (K times smaller; see
    /// --keep-size). 1 to 16.
    /// `auto`: a first run at a coarse size (at most 2¹⁶ pixels) estimates the pair's
    /// disparities, then the network runs at the smallest reduction K at which they fit the
    /// cost volume (their 95th percentile at most 0.9·M, the rule of --upscale auto) and the
    /// pair has at most 2²¹ pixels.
    /// Default: as `--downscale auto --keep-size` (reduced only if the pair needs it, the
    /// outputs at the pair's own size); `--downscale 1` runs the pair as it is.
    #[arg(long, value_name = "K|auto")]
    pub downscale: Option<Factor>,
    /// With --downscale: bring the disparity back to the pair's own size and pixels, enlarged
    /// onto the K×K blocks (bilinear) and multiplied by K (the default without --downscale).
    #[arg(long)]
    pub keep_size: bool,
    #[command(flatten)]
    /// The network options (checkpoint, preset, iterations, maximum disparity, upscale; here
    /// `--upscale` defaults to auto).
    pub model: ModelArgs,
    #[command(flatten)]
    /// Where the disparity map goes: `--out` (PFM), `--png16` (KITTI PNG), `--color` (Turbo PNG).
    pub output: OutputArgs,
}

/// How the pair given to [`run_network`] was reduced (`--downscale`).
pub struct Reduction {
    /// The factor K it was reduced by.
    pub k: usize,
    /// The `--downscale` that chose K, for the advice of a memory refusal.
    pub option: Factor,
    /// The network's answer on the reduced pair, when `--downscale auto`'s coarse run was run
    /// at K itself ([`choose_downscale`]).
    pub answer: Option<Tensor<f32>>,
}

impl Reduction {
    /// A pair reduced by a fixed `--downscale k`.
    pub fn fixed(k: usize) -> Self {
        Reduction {
            k,
            option: Factor::Fixed(k),
            answer: None,
        }
    }
}

/// Runs the network on one pair with a progress bar over its stages; `prefix` goes in front of
/// each stage label (e.g. the sample's name). The time counts as network time. Returns the
/// disparity, the enlargement it was run at and the depth of the volume in the enlarged pixels
/// (with `--upscale auto`, those chosen).
/// Each run is first checked against the memory ([`check_memory`]); `reduction` says how the pair
/// was reduced (`None`: not an option), for the advice of a refusal, and may hold the answer at
/// `U = 1` already, which is then not computed again.
pub fn run_network(
    model: &Model,
    (left, right): (&Tensor<f32>, &Tensor<f32>),
    reduction: Option<Reduction>,
    progress: &Progress,
    prefix: &str,
    clock: &mut RunClock,
) -> Result<(Tensor<f32>, usize, usize), CliError> {
    let downscale = reduction.as_ref().map(|r| (r.k, r.option));
    let known = reduction.and_then(|r| r.answer);
    let mut checked = None;
    // One run at enlargement `u` with a volume `depth` deep on views of the pair's size (the
    // pair, or an ensemble member's views of it); the memory is checked once per enlargement.
    let mut run_at = |(u, depth): (usize, usize), (left, right): (&Tensor<f32>, &Tensor<f32>)| {
        let advice = |s: usize| smaller_run(model.upscale, u, downscale, s);
        let enlarged;
        let views = match u {
            1 => (left, right),
            _ => {
                enlarged = (resize_map(left, u as f64), resize_map(right, u as f64));
                (&enlarged.0, &enlarged.1)
            }
        };
        let net = &model.net;
        if checked != Some(u) {
            net.with_volume_depth(depth, || {
                check_memory(model, views, (progress, prefix), &advice)
            })?;
            checked = Some(u);
        }
        let answer =
            net.with_volume_depth(depth, || run_staged(model, views, progress, prefix, clock));
        Ok::<_, CliError>(match u {
            1 => answer,
            _ => shrink_disparity(&answer, u),
        })
    };
    let runs = Stage::count(model.iters);
    let depth = model.net.config.max_disp;
    let (mut first, (u, depth)) = match model.upscale {
        Factor::Fixed(u @ 2..) => (None, (u, depth)),
        upscale => {
            let first = match known {
                Some(answer) => {
                    progress.skip(runs);
                    answer
                }
                None => run_at((1, depth), (left, right))?,
            };
            match upscale {
                Factor::Auto => match AUTO_SCALE.deepened(&first, depth, model.deepest) {
                    (1, _) => (Some(first), (1, depth)),
                    chosen => {
                        progress.extend(runs);
                        (None, chosen)
                    }
                },
                Factor::Fixed(_) => (Some(first), (1, depth)),
            }
        }
    };
    progress.extend(runs * (model.ensemble as u64 - 1));
    // The first member is the pair as given: its answer at U = 1 may be known already.
    let member = |l: &Tensor<f32>, r: &Tensor<f32>| match first.take() {
        Some(answer) => Ok(answer),
        None => run_at((u, depth), (l, r)),
    };
    Ok((ensembled(model.ensemble, (left, right), member)?, u, depth))
}

/// How to run a pair `s` times smaller (per side) than the run at enlargement `u` that
/// [`check_memory`] refused: a smaller enlargement, or a larger `--downscale` (auto, if it did
/// not choose this run's).
fn smaller_run(upscale: Factor, u: usize, downscale: Option<(usize, Factor)>, s: usize) -> String {
    match (u, downscale) {
        (1, Some((k, Factor::Auto))) => {
            format!("run it at least {s} times smaller (--downscale {})", k * s)
        }
        (1, Some((k, Factor::Fixed(_)))) => format!(
            "run it at least {s} times smaller (--downscale {}, or --downscale auto)",
            k * s
        ),
        (1, None) => {
            "give it a machine with more memory, or a copy of the pair reduced in size".to_string()
        }
        _ => format!("enlarge it less than {u} times (--upscale {upscale})"),
    }
}

/// The network on the pair `(left, right)` as given, its stages on the progress bar (labels
/// after `prefix`), counted as network time.
fn run_staged(
    model: &Model,
    (left, right): (&Tensor<f32>, &Tensor<f32>),
    progress: &Progress,
    prefix: &str,
    clock: &mut RunClock,
) -> Tensor<f32> {
    let mut on_stage = |stage: Stage, done: bool| match done {
        true => progress.step(),
        false => progress.stage(format!("{prefix}{}", stage.label())),
    };
    clock.network(|| infer_staged(&model.net, left, right, model.iters, &mut on_stage))
}

/// `--downscale auto`: the reduction [`AUTO_SCALE`] picks for the full-size pair `(left,
/// right)` from the network's answer at the coarse reduction of [`auto_downscale_bounds`] (one
/// more run on the progress bar, checked against the memory as every run is; `path` names the
/// left image in errors). When it picks the
/// coarse reduction itself, the coarse answer goes with it: it is the network's answer there.
pub fn choose_downscale(
    model: &Model,
    (left, right): (&Tensor<f32>, &Tensor<f32>),
    progress: &Progress,
    clock: &mut RunClock,
    path: &Path,
) -> Result<Reduction, CliError> {
    let (h, w) = size_of(left);
    let (k0, k_max) = auto_downscale_bounds(h, w);
    let (l, r) = downscale_pair((left.clone(), right.clone()), k0, path)?;
    let advice = |s: usize| smaller_run(model.upscale, 1, Some((k0, Factor::Auto)), s);
    check_memory(model, (&l, &r), (progress, "coarse: "), &advice)?;
    progress.extend(Stage::count(model.iters));
    let coarse = run_staged(model, (&l, &r), progress, "coarse: ", clock);
    let k = AUTO_SCALE.reduction(&coarse, k0, h * w, model.pair_depth(), k_max);
    Ok(Reduction {
        k,
        option: Factor::Auto,
        answer: (k == k0).then_some(coarse),
    })
}

/// `--keep-size`: the answer at `--downscale k` brought back to the pair's `size` and pixels
/// ([`enlarge_disparity`]); as it is without the option or when nothing was reduced.
pub fn restore_size(disp: Tensor<f32>, k: usize, size: (usize, usize), keep: bool) -> Tensor<f32> {
    match keep && k > 1 {
        true => enlarge_disparity(&disp, k, size),
        false => disp,
    }
}

/// The range line of a disparity map.
pub fn describe(disp: &Tensor<f32>) -> String {
    let (h, w) = size_of(disp);
    let (lo, hi) = disp
        .data()
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    format!("disparity {w}x{h}: min {lo:.3} px, max {hi:.3} px")
}

impl InferArgs {
    /// `--downscale` and `--keep-size` as given, or, without `--downscale`, the default: auto,
    /// with the outputs at the pair's size.
    fn scale(&self) -> (Factor, bool) {
        match self.downscale {
            Some(k) => (k, self.keep_size),
            None => (Factor::Auto, true),
        }
    }
}

/// `dmio infer`: every check (options, output folders, images, checkpoint) before the network
/// runs; then the network; then the outputs, each written atomically.
pub fn run(args: &InferArgs) -> Result<(), CliError> {
    let mut clock = RunClock::new();
    let model_args = args.model.with_default_upscale(Factor::Auto);
    model_args.check()?;
    if args.output.paths().is_empty() {
        return Err(CliError::input(
            "nothing to write: give --out D.pfm, --png16 D.png and/or --color D_color.png",
        ));
    }
    let (downscale, keep_size) = args.scale();
    check_downscale(downscale)?;
    args.output.check()?;
    let pair = read_pair(&args.left, &args.right)?;
    let model = model_args.load()?;
    let mut progress = Progress::new(Stage::count(model.iters), args.model.quiet);
    let reduction = match downscale {
        Factor::Fixed(k) => Reduction::fixed(k),
        Factor::Auto => choose_downscale(
            &model,
            (&pair.0, &pair.1),
            &progress,
            &mut clock,
            &args.left,
        )?,
    };
    let k = reduction.k;
    let size = size_of(&pair.0);
    let (left, right) = downscale_pair(pair, k, &args.left)?;
    let reduced = Some(reduction);
    let (disp, u, depth) =
        run_network(&model, (&left, &right), reduced, &progress, "", &mut clock)?;
    let disp = restore_size(disp, k, size, keep_size);
    progress.finish();
    if downscale == Factor::Auto {
        println!("--downscale auto: ran at K = {k}");
    }
    if model.upscale == Factor::Auto {
        match depth == model.net.config.max_disp {
            true => println!("--upscale auto: ran at U = {u}"),
            false => println!("--upscale auto: ran at U = {u}, the volume {depth} px deep"),
        }
    }
    println!("{}", describe(&disp));
    for line in args.output.write(&disp)? {
        println!("{line}");
    }
    eprintln!("{}", clock.summary("infer"));
    Ok(())
}
