//! The folder layouts of the stereo benchmarks as their official downloads unpack (spec §18.2,
//! IGEV `core/stereo_datasets.py`): for a dataset, a split and a root folder, the list of
//! samples (left, right, ground truth with its format, and the non-occlusion mask where the
//! dataset has one), in a sorted, deterministic order. Used by `dmio eval --dataset` and by the
//! training data loader.
//!
//! | dataset | root | splits | files |
//! | --- | --- | --- | --- |
//! | `sceneflow` | the merged tree | `TEST` (FlyingThings3D), `TRAIN` (FlyingThings3D + Monkaa + Driving) | `frames_finalpass/<split>/…/left/*.png`, `…/right/…`, `disparity/<split>/…/left/*.pfm` |
//! | `kitti2012` | KITTI 2012 | `training` | `training/colored_0/*_10.png`, `colored_1`, GT `disp_occ` |
//! | `kitti2015` | KITTI 2015 | `training` | `training/image_2/*_10.png`, `image_3`, GT `disp_occ_0` |
//! | `middlebury` | MiddEval3 (or its parent) | `trainingF`, `trainingH`, `trainingQ` | `<split>/<scene>/im0.png, im1.png, disp0GT.pfm, mask0nocc.png` |
//! | `eth3d` | ETH3D two-view | `training` | `two_view_training/<scene>/im0.png, im1.png`, `two_view_training_gt/<scene>/disp0GT.pfm, mask0nocc.png` |

use super::disparity::GtFormat;
use super::IoError;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// A benchmark with a known folder layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dataset {
    /// Middlebury MiddEval3 (`middlebury`): splits `trainingF`, `trainingH`, `trainingQ`.
    Middlebury,
    /// ETH3D two-view (`eth3d`): split `training`.
    Eth3d,
    /// KITTI 2012 (`kitti2012`): split `training`, GT `disp_occ`.
    Kitti2012,
    /// KITTI 2015 (`kitti2015`): split `training`, GT `disp_occ_0`.
    Kitti2015,
    /// SceneFlow, the merged tree (`sceneflow`): splits `TEST`, `TRAIN`.
    SceneFlow,
}

impl Dataset {
    /// The split names this dataset has (the official folder names), the evaluation default
    /// first.
    pub fn splits(self) -> &'static [&'static str] {
        match self {
            Self::SceneFlow => &["TEST", "TRAIN"],
            Self::Kitti2012 | Self::Kitti2015 | Self::Eth3d => &["training"],
            Self::Middlebury => &["trainingH", "trainingF", "trainingQ"],
        }
    }

    /// The split evaluated when none is named.
    pub fn default_split(self) -> &'static str {
        self.splits()[0]
    }

    /// The official name of `split` for this dataset (case-insensitive; `F`, `H`, `Q` and
    /// `train`/`test` are accepted as short forms), or an error listing the splits.
    pub fn split_name(self, split: &str) -> Result<&'static str, String> {
        let wanted = split.to_lowercase();
        let short = |s: &str| match self {
            Self::Middlebury => s.trim_start_matches("training").to_lowercase(),
            Self::SceneFlow => s.to_lowercase(),
            _ => "train".to_string(),
        };
        self.splits()
            .iter()
            .find(|s| s.to_lowercase() == wanted || short(s) == wanted)
            .copied()
            .ok_or_else(|| {
                format!(
                    "{self} has no split {split:?} (it has {})",
                    self.splits().join(", ")
                )
            })
    }
}

impl FromStr for Dataset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_lowercase().as_str() {
            "middlebury" => Ok(Self::Middlebury),
            "eth3d" => Ok(Self::Eth3d),
            "kitti2012" => Ok(Self::Kitti2012),
            "kitti2015" => Ok(Self::Kitti2015),
            "sceneflow" => Ok(Self::SceneFlow),
            other => Err(format!(
                "unknown dataset {other:?} (middlebury, eth3d, kitti2012, kitti2015, sceneflow)"
            )),
        }
    }
}

impl fmt::Display for Dataset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Middlebury => "middlebury",
            Self::Eth3d => "eth3d",
            Self::Kitti2012 => "kitti2012",
            Self::Kitti2015 => "kitti2015",
            Self::SceneFlow => "sceneflow",
        })
    }
}

/// One stereo pair of a dataset with its ground truth.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    /// A short name unique within the split (the scene, or the path below the split folder).
    pub name: String,
    /// The left image.
    pub left: PathBuf,
    /// The right image, the same size as the left.
    pub right: PathBuf,
    /// The ground-truth disparity map of the left image.
    pub gt: PathBuf,
    /// The format `gt` is stored in.
    pub gt_format: GtFormat,
    /// The non-occlusion mask (255 = non-occluded), for Middlebury and ETH3D.
    pub mask: Option<PathBuf>,
}

/// The entries of `dir` (hidden ones skipped, as a shell glob does), sorted by path.
fn entries(dir: &Path) -> Result<Vec<PathBuf>, IoError> {
    let read =
        std::fs::read_dir(dir).map_err(|e| IoError::new(dir, format!("cannot list: {e}")))?;
    let mut out = Vec::new();
    for entry in read {
        let entry = entry.map_err(|e| IoError::new(dir, format!("cannot list: {e}")))?;
        if !entry.file_name().to_string_lossy().starts_with('.') {
            out.push(entry.path());
        }
    }
    sort_paths(&mut out);
    Ok(out)
}

/// Sorts by the path as a string, as Python's `sorted(glob(...))` does.
fn sort_paths(paths: &mut [PathBuf]) {
    paths.sort_by(|a, b| a.to_string_lossy().cmp(&b.to_string_lossy()));
}

/// The folders exactly `depth` levels below `dir` (0: `dir` itself).
fn folders_at(dir: &Path, depth: usize) -> Result<Vec<PathBuf>, IoError> {
    let mut level = vec![dir.to_path_buf()];
    for _ in 0..depth {
        let mut next = Vec::new();
        for d in &level {
            next.extend(entries(d)?.into_iter().filter(|p| p.is_dir()));
        }
        level = next;
    }
    Ok(level)
}

/// The files of `dir` whose names end with `suffix`, sorted.
fn files_ending(dir: &Path, suffix: &str) -> Result<Vec<PathBuf>, IoError> {
    Ok(entries(dir)?
        .into_iter()
        .filter(|p| p.is_file() && p.to_string_lossy().ends_with(suffix))
        .collect())
}

/// An error unless `path` is an existing file.
fn must_exist(path: PathBuf, what: &str) -> Result<PathBuf, IoError> {
    match path.is_file() {
        true => Ok(path),
        false => Err(IoError::new(&path, format!("{what} is missing"))),
    }
}

/// The folder `dir`, or an error saying which layout was expected.
fn must_be_dir(dir: PathBuf, layout: &str) -> Result<PathBuf, IoError> {
    match dir.is_dir() {
        true => Ok(dir),
        false => Err(IoError::new(
            &dir,
            format!("no such folder (expected the layout {layout})"),
        )),
    }
}

/// The SceneFlow samples of `split` (`TRAIN` or `TEST`): the left images in `left` folders
/// 2 (FlyingThings3D), 1 (Monkaa) and 3 (Driving) levels below `frames_finalpass/TRAIN`, in that
/// order, each group sorted; `TEST` is FlyingThings3D's only.
fn sceneflow(root: &Path, split: &str) -> Result<Vec<Sample>, IoError> {
    let layout = "<root>/frames_finalpass/{TRAIN,TEST}/…/left/*.png and <root>/disparity/…";
    let frames = must_be_dir(root.join("frames_finalpass").join(split), layout)?;
    let depths: &[usize] = if split == "TRAIN" { &[2, 1, 3] } else { &[2] };
    let mut samples = Vec::new();
    for &depth in depths {
        let mut lefts = Vec::new();
        for dir in folders_at(&frames, depth)? {
            let left = dir.join("left");
            if left.is_dir() {
                lefts.extend(files_ending(&left, ".png")?);
            }
        }
        sort_paths(&mut lefts);
        for left in lefts {
            let rel = left
                .strip_prefix(root.join("frames_finalpass"))
                .expect("below root");
            let mut right = left
                .parent()
                .and_then(Path::parent)
                .expect("…/left/x")
                .to_path_buf();
            right.push("right");
            right.push(left.file_name().expect("a file"));
            let gt = root.join("disparity").join(rel).with_extension("pfm");
            samples.push(Sample {
                name: rel.with_extension("").to_string_lossy().into_owned(),
                right: must_exist(right, "right image")?,
                gt: must_exist(gt, "ground-truth disparity")?,
                left,
                gt_format: GtFormat::Pfm,
                mask: None,
            });
        }
    }
    Ok(samples)
}

/// KITTI `training`: `*_10.png` in the left folder, the same name in the right and GT folders.
fn kitti(root: &Path, folders: [&str; 3]) -> Result<Vec<Sample>, IoError> {
    let [l, r, g] = folders;
    let layout = format!("<root>/training/{{{l},{r},{g}}}/*_10.png");
    let training = root.join("training");
    let lefts = files_ending(&must_be_dir(training.join(l), &layout)?, "_10.png")?;
    lefts
        .into_iter()
        .map(|left| {
            let name = left.file_name().expect("a file").to_owned();
            Ok(Sample {
                name: Path::new(&name)
                    .with_extension("")
                    .to_string_lossy()
                    .into_owned(),
                right: must_exist(training.join(r).join(&name), "right image")?,
                gt: must_exist(training.join(g).join(&name), "ground-truth disparity")?,
                left,
                gt_format: GtFormat::Kitti16,
                mask: None,
            })
        })
        .collect()
}

/// Middlebury `training{F,H,Q}`: the scene list is the folder names of `trainingH` (as IGEV
/// takes it; the split's own folder if there is no `trainingH`).
fn middlebury(root: &Path, split: &str) -> Result<Vec<Sample>, IoError> {
    let root = match root.join("MiddEval3").is_dir() {
        true => root.join("MiddEval3"),
        false => root.to_path_buf(),
    };
    let layout = "<root>/training{F,H,Q}/<scene>/{im0.png,im1.png,disp0GT.pfm,mask0nocc.png}";
    let dir = must_be_dir(root.join(split), layout)?;
    let list = match root.join("trainingH").is_dir() {
        true => root.join("trainingH"),
        false => dir.clone(),
    };
    let scenes: Vec<PathBuf> = entries(&list)?.into_iter().filter(|p| p.is_dir()).collect();
    scenes
        .iter()
        .map(|s| {
            let name = s
                .file_name()
                .expect("a folder")
                .to_string_lossy()
                .into_owned();
            let scene = dir.join(&name);
            Ok(Sample {
                left: must_exist(scene.join("im0.png"), "left image")?,
                right: must_exist(scene.join("im1.png"), "right image")?,
                gt: must_exist(scene.join("disp0GT.pfm"), "ground-truth disparity")?,
                gt_format: GtFormat::Pfm,
                mask: Some(must_exist(
                    scene.join("mask0nocc.png"),
                    "non-occlusion mask",
                )?),
                name,
            })
        })
        .collect()
}

/// ETH3D two-view training: images in `two_view_training/<scene>`, GT and mask in
/// `two_view_training_gt/<scene>`.
fn eth3d(root: &Path) -> Result<Vec<Sample>, IoError> {
    let layout = "<root>/two_view_training/<scene>/{im0,im1}.png and <root>/two_view_training_gt/<scene>/{disp0GT.pfm,mask0nocc.png}";
    let images = must_be_dir(root.join("two_view_training"), layout)?;
    let gts = root.join("two_view_training_gt");
    let scenes: Vec<PathBuf> = entries(&images)?
        .into_iter()
        .filter(|p| p.is_dir())
        .collect();
    scenes
        .iter()
        .map(|scene| {
            let name = scene
                .file_name()
                .expect("a folder")
                .to_string_lossy()
                .into_owned();
            Ok(Sample {
                left: must_exist(scene.join("im0.png"), "left image")?,
                right: must_exist(scene.join("im1.png"), "right image")?,
                gt: must_exist(
                    gts.join(&name).join("disp0GT.pfm"),
                    "ground-truth disparity",
                )?,
                gt_format: GtFormat::Pfm,
                mask: Some(must_exist(
                    gts.join(&name).join("mask0nocc.png"),
                    "non-occlusion mask",
                )?),
                name,
            })
        })
        .collect()
}

/// The samples of `dataset`'s `split` (see [`Dataset::split_name`]) under `root`, in a sorted,
/// deterministic order. A missing folder or file of the layout is an error naming it; a split
/// without samples is an error too.
pub fn list_samples(dataset: Dataset, split: &str, root: &Path) -> Result<Vec<Sample>, IoError> {
    let split = dataset
        .split_name(split)
        .map_err(|e| IoError::new(root, e))?;
    let samples = match dataset {
        Dataset::SceneFlow => sceneflow(root, split)?,
        Dataset::Kitti2012 => kitti(root, ["colored_0", "colored_1", "disp_occ"])?,
        Dataset::Kitti2015 => kitti(root, ["image_2", "image_3", "disp_occ_0"])?,
        Dataset::Middlebury => middlebury(root, split)?,
        Dataset::Eth3d => eth3d(root)?,
    };
    if samples.is_empty() {
        return Err(IoError::new(
            root,
            format!("no {dataset} {split} samples found"),
        ));
    }
    Ok(samples)
}
