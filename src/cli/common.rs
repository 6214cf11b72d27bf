//! What the subcommands share: the error type and its exit codes, the model options and
//! checkpoint loading, the up-front checks of inputs and outputs, and the final summary line.

use super::memory::check_max_memory;
use crate::dmio::bundled::bundled_file;
use crate::dmio::config::Config;
#[cfg(doc)]
use crate::dmio::ensemble::ensembled;
use crate::dmio::ensemble::SIZES as ENSEMBLE_SIZES;
use crate::dmio::model::Dmio;
use crate::dmio::refinement::MAX_PASSES;
use crate::dmio::rescale::{coarse_factor, AutoScale, MAX_UPSCALE};
use crate::eval::downscale::box_downscale;
use crate::io::{check_output_path, read_image, IoError};
use crate::layers::checkpoint::load_checkpoint_file;
use crate::layers::Module;
use crate::tensor::io::SafetensorsFile;
use crate::tensor::Tensor;
use clap::Args;
use serde_json::Value;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The most iterations a run may ask for.
pub const MAX_ITERS: usize = 32;

/// The smallest image side the network takes (its coarsest feature map is 1/32).
pub const MIN_SIDE: usize = 32;

/// Why a subcommand failed. Bad input (a file, an image, a checkpoint, an argument) exits
/// with code 2; any other failure with 1. The message is one line naming the file or option.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CliError {
    /// Something the user gave is wrong: exit code 2.
    Input(String),
    /// The run itself failed (e.g. a write to a full disk): exit code 1.
    Failed(String),
}

impl CliError {
    /// A bad-input error.
    pub fn input(message: impl Into<String>) -> Self {
        Self::Input(message.into())
    }

    /// The process exit code: 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Input(_) => 2,
            Self::Failed(_) => 1,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Input(m) | Self::Failed(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for CliError {}

impl From<IoError> for CliError {
    fn from(e: IoError) -> Self {
        Self::Input(e.to_string())
    }
}

/// Prints `error: <message>` on stderr and gives the exit code (for the binary's `main`).
pub fn exit_with(result: Result<(), CliError>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::from(e.exit_code())
        }
    }
}

/// The options that choose and run a model.
#[derive(Args, Debug, Clone)]
pub struct ModelArgs {
    /// Checkpoint (safetensors). A file written by dmio carries its config; a bare state_dict
    /// (e.g. converted from the official IGEV .pth, `module.` prefix accepted) needs --preset.
    /// Default: the bundled model (weights/dmio-tiny.safetensors, embedded at build time).
    #[arg(long, value_name = "W.safetensors")]
    pub weights: Option<PathBuf>,
    /// Network preset: igev, dmio, tiny or tiny-igev. With a checkpoint that carries its config, the two
    /// must agree.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Update iterations N, 1 to 32 (default: the config's, 32 for igev/dmio, 8 for tiny).
    #[arg(long, value_name = "N")]
    pub iters: Option<usize>,
    /// Maximum disparity M of the cost volume at full resolution, in the pair's pixels; M·U
    /// (with --upscale U) must be a multiple of 32 (default: the config's).
    #[arg(long, value_name = "M")]
    pub max_disp: Option<usize>,
    /// Run the network on the pair enlarged U times (bilinear), with a cost volume U times as
    /// deep, and bring its disparity back to the pair's size (bilinear, divided by U): finer
    /// 1/4-resolution features for small structures. 1 to 4. With --max-disp M/U (M the
    /// config's) the volume keeps the depth the network was trained with, which can be more
    /// accurate when the pair's disparities fit in M/U. `auto`: a first run at the pair's size,
    /// then, if its disparities leave room, a second run enlarged by the largest U whose
    /// disparities fit a volume a third deeper than M (4/3·M down to a multiple of 32; the
    /// first run's 95th percentile times U at most 0.9 of that depth) and whose enlarged pair has
    /// at most 2²¹ pixels, with the volume as deep as they need (the percentile times U over
    /// 0.9, up to a multiple of 32, at least M; with --max-disp, M). The rule was chosen on
    /// procedural scenes: `examples/autoscale.rs`, `examples/deep_auto.rs`. Default: auto for
    /// `dmio infer`, 1 for `dmio eval` (which measures the settings it is given).
    #[arg(long, value_name = "U|auto")]
    pub upscale: Option<Factor>,
    /// Run the network's refinement this many times, each pass on the previous one's answer,
    /// 1 to 16 (default: the config's). Needs a network with a refinement.
    #[arg(long, value_name = "P")]
    pub refinement_passes: Option<usize>,
    /// Run the network N times, on the pair as given, flipped upside down and shifted by one
    /// pixel (both views alike, so the disparities stay), and answer the per-pixel median:
    /// 1, 2, 4 or 8 runs (default 1). Each run costs what the first does; 4 lowered bad-2 on
    /// procedural scenes and on Aloe (`examples/ensemble.rs`). Not the paper's.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub ensemble: usize,
    /// Refuse a pair whose run would take more than this many GiB (the whole process at the
    /// network's peak), estimated from a first run on its top 64 rows; checked for any pair
    /// with more rows. Without it, pairs of more than 2²⁰ pixels are checked against what the
    /// process holds plus the memory the system has available.
    #[arg(long, value_name = "GiB")]
    pub max_memory: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// A loaded network, the iteration count and the enlargement (`--upscale`) to run it with.
pub struct Model {
    /// The network, loaded and in evaluation mode.
    pub net: Dmio<f32>,
    /// Update iterations per pair: `--iters`, or the config's `infer_iters`.
    pub iters: usize,
    /// How the pair is enlarged before the network runs (`--upscale`).
    pub upscale: Factor,
    /// The most GiB a run may take (`--max-memory`; see [`super::memory::check_memory`]).
    pub max_memory: Option<f64>,
    /// Runs whose answers' median is the answer (`--ensemble`; see [`ensembled`]).
    pub ensemble: usize,
    /// The deepest cost volume (enlarged pixels) `--upscale auto` may run an enlarged pair with:
    /// [`AUTO_DEEPENING`] times the config's depth, or the depth `--max-disp` fixes.
    pub deepest: usize,
}

/// How much deeper than the config's (a third, rounded down to a multiple of 32) `--upscale
/// auto` may make the cost volume of an enlarged pair, chosen on procedural scenes
/// (`examples/deep_auto.rs`).
pub const AUTO_DEEPENING: f64 = 4.0 / 3.0;

/// `--upscale` or `--downscale`: a fixed factor, or the rule of [`AUTO_SCALE`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Factor {
    /// The pair enlarged (`--upscale`; the cost volume as many times as deep) or reduced
    /// (`--downscale`) this many times; 1: as given.
    Fixed(usize),
    /// `--upscale`: a first run at the pair's size, then one enlarged as [`AUTO_SCALE`] picks,
    /// the cost volume as deep as the config says, in enlarged pixels. `--downscale`: a run at
    /// the [`coarse_factor`] reduction, then one reduced as [`AUTO_SCALE`] picks.
    Auto,
}

/// The rule of `--upscale auto` and `--downscale auto`, chosen on procedural scenes
/// (`examples/autoscale.rs`).
pub const AUTO_SCALE: AutoScale = AutoScale {
    quantile: 0.95,
    fill: 0.9,
    max_pixels: MAX_AUTO_PIXELS,
};

/// The most pixels `--upscale auto` enlarges a pair to, and `--downscale auto` leaves it: 2²¹,
/// about 1450 × 1450 (the bundled model takes about 2 KiB per pixel, so some 4 GiB).
pub const MAX_AUTO_PIXELS: usize = 1 << 21;

/// The most pixels of the coarse run of `--downscale auto`: 2¹⁶, about 256 × 256 (a fraction of
/// a second with the bundled model).
pub const COARSE_PIXELS: usize = 1 << 16;

impl std::str::FromStr for Factor {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            _ => s
                .parse()
                .map(Self::Fixed)
                .map_err(|_| format!("{s:?} is neither a whole factor nor auto")),
        }
    }
}

impl fmt::Display for Factor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Fixed(u) => write!(f, "{u}"),
            Self::Auto => f.write_str("auto"),
        }
    }
}

impl Model {
    /// The largest disparity the cost volume holds in the pixels of the pair as given: the
    /// config's depth, divided by a fixed `--upscale` factor that deepened it.
    pub fn pair_depth(&self) -> usize {
        self.net.config.max_disp / self.upscale.depth_factor()
    }
}

impl Factor {
    /// How many times deeper than configured the cost volume is (auto: not deeper).
    fn depth_factor(self) -> usize {
        match self {
            Self::Fixed(u) => u,
            Self::Auto => 1,
        }
    }
}

/// Fields of a config that do not change the network a checkpoint holds: the preset's name, the
/// training-only settings and the run-time defaults (`--iters`, `--max-disp`,
/// `--refinement-passes` override those).
const RUNTIME_FIELDS: [&str; 7] = [
    "preset",
    "train_iters",
    "infer_iters",
    "max_disp",
    "training",
    "reproject",
    "refinement_passes",
];

/// The first field (dotted path) where two config JSON objects differ, with both values.
fn first_difference(a: &Value, b: &Value, prefix: &str) -> Option<(String, String, String)> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .filter(|k| !(prefix.is_empty() && RUNTIME_FIELDS.contains(&k.as_str())))
                .find_map(|k| {
                    let (va, vb) = (
                        x.get(k).unwrap_or(&Value::Null),
                        y.get(k).unwrap_or(&Value::Null),
                    );
                    first_difference(va, vb, &format!("{prefix}{k}."))
                })
        }
        _ if a == b => None,
        _ => Some((
            prefix.trim_end_matches('.').to_string(),
            a.to_string(),
            b.to_string(),
        )),
    }
}

/// At most `n` of the "; "-separated problems of a checkpoint error, so that a file with
/// hundreds of wrong tensors still gives a readable line.
fn shorten(message: &str, n: usize) -> String {
    let parts: Vec<&str> = message.split("; ").collect();
    match parts.len() > n {
        true => format!("{}; … and {} more", parts[..n].join("; "), parts.len() - n),
        false => message.to_string(),
    }
}

impl ModelArgs {
    /// These options with `--upscale` set to `default` if it was not given.
    pub fn with_default_upscale(&self, default: Factor) -> ModelArgs {
        ModelArgs {
            upscale: Some(self.upscale.unwrap_or(default)),
            ..self.clone()
        }
    }

    /// `--upscale`, 1 if it was not given (see [`ModelArgs::with_default_upscale`]).
    fn upscale(&self) -> Factor {
        self.upscale.unwrap_or(Factor::Fixed(1))
    }

    /// Checks the options that need no file: `--iters` range, `--max-disp`, `--upscale`,
    /// `--ensemble`, `--refinement-passes`, the preset name.
    /// Run before anything is read, so a bad option fails at once.
    pub fn check(&self) -> Result<(), CliError> {
        if let Some(n) = self.iters {
            check_iters(n)?;
        }
        if let Factor::Fixed(u) = self.upscale() {
            if !(1..=MAX_UPSCALE).contains(&u) {
                return Err(CliError::input(format!(
                    "--upscale {u}: the factor must be between 1 and {MAX_UPSCALE}"
                )));
            }
        }
        let u = self.upscale().depth_factor();
        // The network's cost volume is `M·U` deep, which its 1/32-resolution stages must divide.
        match self.max_disp {
            Some(m) if m == 0 || !(m * u).is_multiple_of(32) => {
                let what = match u {
                    1 => "must be a positive multiple of 32".to_string(),
                    _ => format!(
                        "times --upscale {u} ({}) must be a positive multiple of 32",
                        m * u
                    ),
                };
                return Err(CliError::input(format!("--max-disp {m}: {what}")));
            }
            _ => {}
        }
        if !ENSEMBLE_SIZES.contains(&self.ensemble) {
            return Err(CliError::input(format!(
                "--ensemble {}: must be 1, 2, 4 or 8",
                self.ensemble
            )));
        }
        if let Some(p) = self.refinement_passes {
            if !(1..=MAX_PASSES).contains(&p) {
                return Err(CliError::input(format!(
                    "--refinement-passes {p}: must be between 1 and {MAX_PASSES}"
                )));
            }
        }
        check_max_memory(self.max_memory)?;
        if let Some(p) = &self.preset {
            Config::preset(p)
                .map_err(|e| CliError::input(format!("--preset {p}: {}", e.problem)))?;
        }
        Ok(())
    }

    /// The config the checkpoint is run with: the file's own (checked against `--preset` if
    /// given), or the preset's for a bare state_dict; `--max-disp` applied (times `--upscale`:
    /// the network sees disparities enlarged with the pair) and `--refinement-passes`;
    /// validated.
    pub fn config(&self) -> Result<Config, CliError> {
        self.config_of(&self.open()?)
    }

    /// The checkpoint: `--weights`, or the bundled one.
    fn open(&self) -> Result<SafetensorsFile, CliError> {
        match &self.weights {
            Some(path) => SafetensorsFile::open(path).map_err(|e| CliError::input(e.0)),
            None => Ok(bundled_file()),
        }
    }

    /// [`ModelArgs::config`] of an opened checkpoint.
    fn config_of(&self, file: &SafetensorsFile) -> Result<Config, CliError> {
        let shown = file.name();
        let meta = file.metadata().map_err(|e| CliError::input(e.0))?;
        let preset = match &self.preset {
            Some(p) => Some(
                Config::preset(p)
                    .map_err(|e| CliError::input(format!("--preset {p}: {}", e.problem)))?,
            ),
            None => None,
        };
        let mut config = match (meta.get(crate::dmio::checkpoint::CONFIG_KEY), preset) {
            (Some(text), preset) => {
                let own = Config::from_json(text)
                    .map_err(|e| CliError::input(format!("{shown}: {e}")))?;
                if let Some(p) = preset {
                    if let Some((field, mine, theirs)) =
                        first_difference(&own.to_json(), &p.to_json(), "")
                    {
                        return Err(CliError::input(format!(
                            "{shown}: the checkpoint's config (preset {:?}) disagrees with --preset {}: {field} is {mine} in the file, {theirs} in the preset",
                            own.preset, p.preset
                        )));
                    }
                }
                own
            }
            (None, Some(p)) => p,
            (None, None) => {
                return Err(CliError::input(format!(
                    "{shown}: the checkpoint has no config (a bare state_dict): name its preset with --preset igev|dmio|tiny"
                )))
            }
        };
        if let Some(m) = self.max_disp {
            config.max_disp = m;
        }
        config.max_disp *= self.upscale().depth_factor();
        if let Some(passes) = self.refinement_passes {
            if config.refinement == 0 {
                return Err(CliError::input(format!(
                    "--refinement-passes {passes}: {shown} has no refinement to repeat"
                )));
            }
            config.refinement_passes = passes;
        }
        config
            .validate()
            .map_err(|e| CliError::input(format!("{shown}: {e}")))?;
        Ok(config)
    }

    /// Loads the checkpoint strictly (an error names each missing, unexpected or misshaped
    /// tensor) into a network in evaluation mode, and settles the iteration count.
    pub fn load(&self) -> Result<Model, CliError> {
        let file = self.open()?;
        let config = self.config_of(&file)?;
        let iters = self.iters.unwrap_or(config.infer_iters);
        check_iters(iters)?;
        let net = Dmio::<f32>::new(config, 0);
        load_checkpoint_file(&file, &net).map_err(|e| CliError::input(shorten(&e.0, 6)))?;
        net.set_training(false);
        let depth = net.config.max_disp;
        let deepest = match self.max_disp {
            Some(_) => depth,
            None => ((depth as f64 * AUTO_DEEPENING / 32.0).floor() as usize * 32).max(depth),
        };
        Ok(Model {
            net,
            iters,
            upscale: self.upscale(),
            max_memory: self.max_memory,
            ensemble: self.ensemble,
            deepest,
        })
    }
}

/// `n` iterations are allowed (1 to [`MAX_ITERS`]).
pub fn check_iters(n: usize) -> Result<(), CliError> {
    match (1..=MAX_ITERS).contains(&n) {
        true => Ok(()),
        false => Err(CliError::input(format!(
            "--iters {n}: the number of iterations must be between 1 and {MAX_ITERS}"
        ))),
    }
}

/// Checks every output path before any work is done (see [`check_output_path`]).
pub fn check_outputs<'a>(paths: impl IntoIterator<Item = &'a PathBuf>) -> Result<(), CliError> {
    for p in paths {
        check_output_path(p)?;
    }
    Ok(())
}

/// `(H, W)` of a `[.., H, W]` tensor.
pub fn size_of(t: &Tensor<f32>) -> (usize, usize) {
    let s = t.shape();
    (s[s.len() - 2], s[s.len() - 1])
}

/// Reads a stereo pair: both images must have the same size, at least [`MIN_SIDE`] on a side.
pub fn read_pair(left: &Path, right: &Path) -> Result<(Tensor<f32>, Tensor<f32>), CliError> {
    let l = read_image(left)?;
    let (h, w) = size_of(&l);
    if h < MIN_SIDE || w < MIN_SIDE {
        return Err(CliError::input(format!(
            "{}: the image is {w}x{h}; both sides must be at least {MIN_SIDE} px",
            left.display()
        )));
    }
    let r = read_image(right)?;
    let (rh, rw) = size_of(&r);
    if (rh, rw) != (h, w) {
        return Err(CliError::input(format!(
            "{}: the right image is {rw}x{rh} but the left image {} is {w}x{h}",
            right.display(),
            left.display()
        )));
    }
    Ok((l, r))
}

/// A pair read by [`read_pair`] reduced by `--downscale k` (a `k × k` box filter, see
/// [`box_downscale`]; 1 keeps it); the reduced sides must still be at least [`MIN_SIDE`].
pub fn downscale_pair(
    (l, r): (Tensor<f32>, Tensor<f32>),
    k: usize,
    left: &Path,
) -> Result<(Tensor<f32>, Tensor<f32>), CliError> {
    let (h, w) = size_of(&l);
    if h / k < MIN_SIDE || w / k < MIN_SIDE {
        return Err(CliError::input(format!(
            "{}: the image is {w}x{h}, {}x{} at --downscale {k}; both sides must be at least {MIN_SIDE} px",
            left.display(),
            w / k,
            h / k
        )));
    }
    match k {
        1 => Ok((l, r)),
        k => Ok((box_downscale(&l, k), box_downscale(&r, k))),
    }
}

/// The largest `--downscale` factor.
pub const MAX_DOWNSCALE: usize = 16;

/// `--downscale K` is allowed (1 to [`MAX_DOWNSCALE`], or auto).
pub fn check_downscale(k: Factor) -> Result<(), CliError> {
    match k {
        Factor::Fixed(k) if !(1..=MAX_DOWNSCALE).contains(&k) => Err(CliError::input(format!(
            "--downscale {k}: the factor must be between 1 and {MAX_DOWNSCALE}"
        ))),
        _ => Ok(()),
    }
}

/// The largest reduction of an `H × W` pair that leaves both sides at least [`MIN_SIDE`] (at
/// most [`MAX_DOWNSCALE`]; 1 for a pair at the minimum already).
pub fn max_downscale(h: usize, w: usize) -> usize {
    (1..=MAX_DOWNSCALE)
        .rev()
        .find(|&k| h.min(w) / k >= MIN_SIDE)
        .unwrap_or(1)
}

/// The reductions of `--downscale auto` for an `H × W` pair: the coarse one its first run is at
/// ([`coarse_factor`] with [`COARSE_PIXELS`]) and the largest allowed ([`max_downscale`]).
pub fn auto_downscale_bounds(h: usize, w: usize) -> (usize, usize) {
    let k_max = max_downscale(h, w);
    (coarse_factor(h, w, COARSE_PIXELS, k_max), k_max)
}

/// Peak resident memory of this process in MiB (`VmHWM` of `/proc/self/status`; 0 where that
/// is not available).
pub fn peak_memory_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    kib / 1024.0
}

/// Wall-clock bookkeeping of a run, for the final summary line.
pub struct RunClock {
    start: Instant,
    network: f64,
}

impl Default for RunClock {
    fn default() -> Self {
        Self::new()
    }
}

impl RunClock {
    /// Starts the clock.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            network: 0.0,
        }
    }

    /// Runs `f`, counting its time as network time.
    pub fn network<R>(&mut self, f: impl FnOnce() -> R) -> R {
        let t = Instant::now();
        let out = f();
        self.network += t.elapsed().as_secs_f64();
        out
    }

    /// Seconds since the start.
    pub fn total(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Seconds spent in [`RunClock::network`].
    pub fn network_seconds(&self) -> f64 {
        self.network
    }

    /// `dmio <command>: 12.34 s (network 11.90 s), peak memory 812.4 MiB`, printed on stderr.
    pub fn summary(&self, command: &str) -> String {
        format!(
            "dmio {command}: {:.2} s (network {:.2} s), peak memory {:.1} MiB",
            self.total(),
            self.network,
            peak_memory_mib()
        )
    }
}
