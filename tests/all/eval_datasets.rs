//! Benchmark layouts and the evaluation protocol (spec §18.2, §19): the sample listings of each
//! dataset and split on small synthetic trees built here (order, paths, the Middlebury scene
//! list, errors for missing files), the per-dataset valid rules and aggregations as unit cases,
//! and `dmio eval --dataset` on each tree against metrics recomputed here from the network's
//! predictions with the rules written out independently.

use dmio::dmio::model::Dmio;
use dmio::eval::{Aggregation, Counts, Protocol};
use dmio::io::datasets::{list_samples, Dataset};
use dmio::io::{read_image, GroundTruth, GtFormat};
use dmio::layers::Module;
use dmio::tensor::Tensor;
use std::path::Path;
use std::process::Command;

const H: u32 = 32;
const W: u32 = 64;
const N: usize = (H * W) as usize;

// ---- tree builders -----------------------------------------------------------------------

fn mkdir(p: &Path) {
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
}

fn png(path: &Path, seed: u32) {
    mkdir(path);
    image::RgbImage::from_fn(W, H, |x, y| {
        let v = (x * 37 + y * 11 + seed * 101) ^ (x * y + seed);
        image::Rgb([v as u8, (v >> 3) as u8, (v * 7) as u8])
    })
    .save(path)
    .unwrap();
}

fn pfm(path: &Path, values: &[f32]) {
    mkdir(path);
    let mut b = format!("Pf\n{W} {H}\n-1\n").into_bytes();
    for y in (0..H as usize).rev() {
        b.extend(
            values[y * W as usize..(y + 1) * W as usize]
                .iter()
                .flat_map(|v| v.to_le_bytes()),
        );
    }
    std::fs::write(path, b).unwrap();
}

fn kitti(path: &Path, values: &[f32]) {
    mkdir(path);
    let raw: Vec<u16> = values.iter().map(|v| (v * 256.0).round() as u16).collect();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(W, H, raw)
        .unwrap()
        .save(path)
        .unwrap();
}

fn mask(path: &Path, values: &[u8]) {
    mkdir(path);
    image::GrayImage::from_raw(W, H, values.to_vec())
        .unwrap()
        .save(path)
        .unwrap();
}

/// Ground truth of sample `s`: disparities 5..35 with every kind of special value the valid
/// rules must handle: 250 (≥ 192), 600 (≥ 512), +inf (PFM only) and 0 (KITTI's invalid); for
/// sample 1 a large unknown block, so that images differ in their valid counts.
fn gt_values(s: usize, kitti: bool) -> Vec<f32> {
    let unknown = if kitti { 0.0 } else { f32::INFINITY };
    (0..N)
        .map(|i| match i {
            _ if s == 1 && i < 700 => unknown,
            _ if i % 11 == 0 => 250.0,
            _ if i % 17 == 0 && !kitti => 600.0,
            _ if i % 13 == 0 => {
                if kitti {
                    0.0
                } else {
                    f32::INFINITY
                }
            }
            _ => 5.0 + ((i * 7 + s * 13) % 61) as f32 * 0.5,
        })
        .collect()
}

/// The non-occlusion mask of sample `s`: 128 (occluded) or 0 (unknown) here and there, and
/// for sample 1 a large occluded block, so that images differ in their valid counts.
fn mask_values(s: usize) -> Vec<u8> {
    (0..N)
        .map(|i| match i {
            _ if s == 1 && i < 1500 => 128,
            _ if i % 5 == 0 => 128,
            _ if i % 7 == 0 => 0,
            _ => 255,
        })
        .collect()
}

/// Builds `dataset`'s tree under `root` with two samples (SceneFlow: two TEST and three TRAIN,
/// one per subset); returns the expected sample names in listing order (SceneFlow: TEST).
fn build(dataset: Dataset, root: &Path) -> Vec<String> {
    match dataset {
        Dataset::SceneFlow => {
            let rel = ["TEST/A/0001/left/0006.png", "TEST/A/0000/left/0007.png"];
            let train = [
                "TRAIN/B/0003/left/0010.png",
                "TRAIN/funnyworld/left/0001.png",
                "TRAIN/15mm/forwards/fast/left/0002.png",
            ];
            for (s, r) in rel.iter().chain(&train).enumerate() {
                png(&root.join("frames_finalpass").join(r), 2 * s as u32);
                png(
                    &root
                        .join("frames_finalpass")
                        .join(r.replace("/left/", "/right/")),
                    2 * s as u32 + 1,
                );
                pfm(
                    &root.join("disparity").join(r.replace(".png", ".pfm")),
                    &gt_values(s, false),
                );
            }
            vec![
                "TEST/A/0000/left/0007".into(),
                "TEST/A/0001/left/0006".into(),
            ]
        }
        Dataset::Kitti2012 | Dataset::Kitti2015 => {
            let [l, r, g] = match dataset {
                Dataset::Kitti2012 => ["colored_0", "colored_1", "disp_occ"],
                _ => ["image_2", "image_3", "disp_occ_0"],
            };
            let t = root.join("training");
            for (s, name) in ["000001_10.png", "000000_10.png"].iter().enumerate() {
                png(&t.join(l).join(name), 2 * s as u32);
                png(&t.join(r).join(name), 2 * s as u32 + 1);
                kitti(&t.join(g).join(name), &gt_values(s, true));
            }
            // Not a `_10` frame: not listed.
            png(&t.join(l).join("000000_11.png"), 9);
            vec!["000000_10".into(), "000001_10".into()]
        }
        Dataset::Middlebury => {
            for (s, scene) in ["Piano", "Adirondack"].iter().enumerate() {
                for split in ["trainingH", "trainingF"] {
                    let d = root.join("MiddEval3").join(split).join(scene);
                    png(&d.join("im0.png"), 2 * s as u32);
                    png(&d.join("im1.png"), 2 * s as u32 + 1);
                    pfm(&d.join("disp0GT.pfm"), &gt_values(s, false));
                    mask(&d.join("mask0nocc.png"), &mask_values(s));
                }
            }
            // A scene only in trainingF: the scene list comes from trainingH.
            png(&root.join("MiddEval3/trainingF/Extra/im0.png"), 5);
            vec!["Adirondack".into(), "Piano".into()]
        }
        Dataset::Eth3d => {
            for (s, scene) in ["playground_1l", "delivery_area_1l"].iter().enumerate() {
                let d = root.join("two_view_training").join(scene);
                png(&d.join("im0.png"), 2 * s as u32);
                png(&d.join("im1.png"), 2 * s as u32 + 1);
                let g = root.join("two_view_training_gt").join(scene);
                pfm(&g.join("disp0GT.pfm"), &gt_values(s, false));
                mask(&g.join("mask0nocc.png"), &mask_values(s));
            }
            // Hidden entries are skipped, as a glob does.
            std::fs::create_dir_all(root.join("two_view_training/.cache")).unwrap();
            vec!["delivery_area_1l".into(), "playground_1l".into()]
        }
    }
}

const ALL: [Dataset; 5] = [
    Dataset::Middlebury,
    Dataset::Eth3d,
    Dataset::Kitti2012,
    Dataset::Kitti2015,
    Dataset::SceneFlow,
];

// ---- listings ----------------------------------------------------------------------------

#[test]
fn listings_follow_the_official_layouts_in_sorted_order() {
    for dataset in ALL {
        let dir = tempfile::tempdir().unwrap();
        let names = build(dataset, dir.path());
        let samples = list_samples(dataset, dataset.default_split(), dir.path()).unwrap();
        let got: Vec<&str> = samples.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(got, names, "{dataset}");
        for s in &samples {
            for p in [&s.left, &s.right, &s.gt] {
                assert!(p.is_file(), "{dataset}: {}", p.display());
            }
            assert_eq!(
                s.mask.is_some(),
                matches!(dataset, Dataset::Middlebury | Dataset::Eth3d),
                "{dataset}"
            );
            let want = if matches!(dataset, Dataset::Kitti2012 | Dataset::Kitti2015) {
                GtFormat::Kitti16
            } else {
                GtFormat::Pfm
            };
            assert_eq!(s.gt_format, want);
        }
        // Deterministic: the same list twice.
        assert_eq!(
            list_samples(dataset, dataset.default_split(), dir.path()).unwrap(),
            samples
        );
    }
}

#[test]
fn sceneflow_paths_and_training_order() {
    let dir = tempfile::tempdir().unwrap();
    build(Dataset::SceneFlow, dir.path());
    let root = dir.path();
    let test = list_samples(Dataset::SceneFlow, "TEST", root).unwrap();
    let s = &test[0];
    assert_eq!(
        s.left,
        root.join("frames_finalpass/TEST/A/0000/left/0007.png")
    );
    assert_eq!(
        s.right,
        root.join("frames_finalpass/TEST/A/0000/right/0007.png")
    );
    assert_eq!(s.gt, root.join("disparity/TEST/A/0000/left/0007.pfm"));
    // TRAIN: FlyingThings3D (…/*/*/left), then Monkaa (…/*/left), then Driving (…/*/*/*/left).
    let train = list_samples(Dataset::SceneFlow, "train", root).unwrap();
    let names: Vec<&str> = train.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "TRAIN/B/0003/left/0010",
            "TRAIN/funnyworld/left/0001",
            "TRAIN/15mm/forwards/fast/left/0002"
        ]
    );
}

#[test]
fn middlebury_resolutions_take_the_trainingh_scene_list() {
    let dir = tempfile::tempdir().unwrap();
    build(Dataset::Middlebury, dir.path());
    // Root = MiddEval3 itself, or its parent.
    for root in [dir.path().to_path_buf(), dir.path().join("MiddEval3")] {
        let f = list_samples(Dataset::Middlebury, "F", &root).unwrap();
        let names: Vec<&str> = f.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["Adirondack", "Piano"], "Extra is not in trainingH");
        assert!(f[0]
            .left
            .ends_with("MiddEval3/trainingF/Adirondack/im0.png"));
        assert!(f[0]
            .mask
            .as_ref()
            .unwrap()
            .ends_with("trainingF/Adirondack/mask0nocc.png"));
    }
    // trainingQ does not exist here.
    let e = list_samples(Dataset::Middlebury, "trainingQ", dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("trainingQ: no such folder (expected the layout"),
        "{e}"
    );
}

#[test]
fn missing_files_and_bad_splits_are_named() {
    let dir = tempfile::tempdir().unwrap();
    build(Dataset::Kitti2015, dir.path());
    std::fs::remove_file(dir.path().join("training/image_3/000001_10.png")).unwrap();
    let e = list_samples(Dataset::Kitti2015, "training", dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("training/image_3/000001_10.png: right image is missing"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    build(Dataset::Eth3d, dir.path());
    std::fs::remove_file(
        dir.path()
            .join("two_view_training_gt/playground_1l/mask0nocc.png"),
    )
    .unwrap();
    let e = list_samples(Dataset::Eth3d, "training", dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("playground_1l/mask0nocc.png: non-occlusion mask is missing"),
        "{e}"
    );
    let e = list_samples(Dataset::SceneFlow, "val", dir.path())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("sceneflow has no split \"val\" (it has TEST, TRAIN)"),
        "{e}"
    );
    let empty = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(empty.path().join("training/colored_0")).unwrap();
    let e = list_samples(Dataset::Kitti2012, "training", empty.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no kitti2012 training samples found"), "{e}");
}

// ---- valid rules and aggregation, by hand -------------------------------------------------

fn truth(disp: Vec<f32>, valid: Vec<f32>) -> GroundTruth {
    let n = disp.len();
    GroundTruth {
        disp: Tensor::new(&[1, 1, 1, n], disp),
        valid: Tensor::new(&[1, 1, 1, n], valid),
    }
}

#[test]
fn valid_rules_per_dataset() {
    // gt:      10   191.9  192   300   600   inf   0
    // valid:   1    1      1     1     1     0     0   (the format's flag: PFM finite / KITTI > 0)
    // mask:    255  255    255   255   255   255   128
    let gt = truth(
        vec![10.0, 191.9, 192.0, 300.0, 600.0, f32::INFINITY, 0.0],
        vec![1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
    );
    let m = Tensor::new(
        &[1, 1, 1, 7],
        vec![255.0, 255.0, 255.0, 255.0, 255.0, 255.0, 128.0],
    );
    let rule = |d: Option<Dataset>, mask: Option<&Tensor<f32>>| Protocol::of(d).valid(&gt, mask);
    let t = true;
    let f = false;
    assert_eq!(rule(None, None), [t, t, t, t, t, f, f]);
    assert_eq!(rule(Some(Dataset::SceneFlow), None), [t, t, f, f, f, f, f]);
    assert_eq!(rule(Some(Dataset::Kitti2015), None), [t, t, f, f, f, f, f]);
    // Middlebury: mask = 255 and gt < 192 (inf fails it); the format flag is not consulted.
    assert_eq!(
        rule(Some(Dataset::Middlebury), Some(&m)),
        [t, t, f, f, f, f, f]
    );
    // ETH3D: gt < 512 and mask = 255; 300 counts here.
    assert_eq!(rule(Some(Dataset::Eth3d), Some(&m)), [t, t, t, t, f, f, f]);
}

#[test]
fn per_image_and_pooled_aggregation_by_hand() {
    // Image A: 2 valid pixels, e = 0.5, 4.5 (gt 10, 10) → EPE 2.5, bad-3 50 %, D1 50 %.
    // Image B: 4 valid pixels, e = 0, 0, 0, 1.5 (gt 50) → EPE 0.375, bad-1 25 %, bad-3 0 %.
    // Image C: no valid pixel (EPE NaN): left out of per-image means, adds nothing pooled.
    let a = Counts::of(&[10.5, 14.5], &[10.0, 10.0], &[true, true]);
    let b = Counts::of(&[50.0, 50.0, 50.0, 51.5], &[50.0; 4], &[true; 4]);
    let c = Counts::of(&[1.0], &[2.0], &[false]);
    let images = [a, b, c];
    let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
    // Per image: EPE (2.5 + 0.375)/2 = 1.4375; bad-1 (50 + 25)/2 = 37.5; bad-3 (50 + 0)/2 = 25.
    let per = Protocol {
        dataset: None,
        epe: Aggregation::PerImage,
        outliers: Aggregation::PerImage,
    }
    .aggregate(&images);
    assert!(
        close(per.epe, 1.4375)
            && close(per.bad[0], 37.5)
            && close(per.bad[2], 25.0)
            && close(per.d1, 25.0),
        "{per:?}"
    );
    // Pooled: EPE 6.5/6; bad-1 2/6; bad-3 1/6.
    let pooled = Protocol {
        dataset: None,
        epe: Aggregation::Pooled,
        outliers: Aggregation::Pooled,
    }
    .aggregate(&images);
    assert!(
        close(pooled.epe, 6.5 / 6.0)
            && close(pooled.bad[0], 100.0 / 3.0)
            && close(pooled.bad[2], 100.0 / 6.0),
        "{pooled:?}"
    );
    assert_eq!(per.pixels, 6);
    // The datasets' choices (spec §19 table).
    for (d, epe, out, headline) in [
        (
            Dataset::SceneFlow,
            Aggregation::PerImage,
            Aggregation::Pooled,
            "bad3",
        ),
        (
            Dataset::Kitti2012,
            Aggregation::PerImage,
            Aggregation::Pooled,
            "d1",
        ),
        (
            Dataset::Kitti2015,
            Aggregation::PerImage,
            Aggregation::Pooled,
            "d1",
        ),
        (
            Dataset::Middlebury,
            Aggregation::PerImage,
            Aggregation::PerImage,
            "bad2",
        ),
        (
            Dataset::Eth3d,
            Aggregation::PerImage,
            Aggregation::PerImage,
            "bad1",
        ),
    ] {
        let p = Protocol::of(Some(d));
        assert_eq!(
            (p.epe, p.outliers, p.headline()),
            (epe, out, Some(headline)),
            "{d}"
        );
    }
}

// ---- whole splits through the binary ------------------------------------------------------

/// The valid rule of spec §19 written out again: `gt` as read from the file (KITTI already
/// divided by 256), `m` the mask value.
fn valid_here(d: Dataset, gt: f32, m: Option<u8>) -> bool {
    let nocc = m == Some(255);
    match d {
        Dataset::SceneFlow => gt.is_finite() && gt < 512.0 && gt.abs() < 192.0,
        Dataset::Kitti2012 | Dataset::Kitti2015 => gt > 0.0 && gt.abs() < 192.0,
        Dataset::Middlebury => nocc && gt < 192.0,
        Dataset::Eth3d => nocc && gt < 512.0,
    }
}

/// `(EPE, [bad-1, bad-2, bad-3], D1, valid pixels)` of one image.
type ImageMetrics = (f64, [f64; 3], f64, usize);

/// [`ImageMetrics`] of one image, written out again.
fn image_metrics(pred: &[f32], gt: &[f32], valid: &[bool]) -> ImageMetrics {
    let (mut n, mut sum, mut over, mut d1) = (0usize, 0.0f64, [0usize; 3], 0usize);
    for i in 0..pred.len() {
        if valid[i] {
            let e = (pred[i] as f64 - gt[i] as f64).abs();
            n += 1;
            sum += e;
            for (k, t) in [1.0, 2.0, 3.0].into_iter().enumerate() {
                over[k] += (e > t) as usize;
            }
            d1 += (e > 3.0 && e > 0.05 * gt[i] as f64) as usize;
        }
    }
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    (sum / n as f64, over.map(pct), pct(d1), n)
}

#[test]
fn dmio_eval_dataset_matches_metrics_recomputed_here() {
    let work = tempfile::tempdir().unwrap();
    let ckpt = work.path().join("tiny.safetensors");
    Dmio::<f32>::new(dmio::dmio::config::Config::tiny(), 17)
        .save(&ckpt)
        .unwrap();
    let net = Dmio::<f32>::load(&ckpt, None).unwrap();
    net.set_training(false);
    for dataset in ALL {
        let dir = tempfile::tempdir().unwrap();
        build(dataset, dir.path());
        let out = Command::new(env!("CARGO_BIN_EXE_dmio"))
            .args(["eval", "--dataset", &dataset.to_string(), "--root"])
            .arg(dir.path())
            .args(["--weights"])
            .arg(&ckpt)
            .args(["--iters", "2", "--quiet", "--per-image"])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{dataset}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let json: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();

        // Recompute: predictions from the library's own `infer`, the rules from `valid_here`.
        let samples = list_samples(dataset, dataset.default_split(), dir.path()).unwrap();
        let mut per = Vec::new();
        for sample in &samples {
            assert!(
                stdout.contains(&sample.name),
                "{dataset}: per-image row of {}",
                sample.name
            );
            let (l, r) = (
                read_image(&sample.left).unwrap(),
                read_image(&sample.right).unwrap(),
            );
            let pred = net.infer(&l, &r, 2);
            let gt = dmio::io::read_disparity(&sample.gt, sample.gt_format).unwrap();
            let m: Option<Vec<u8>> = sample
                .mask
                .as_ref()
                .map(|p| image::open(p).unwrap().to_luma8().into_raw());
            let valid: Vec<bool> = (0..N)
                .map(|i| valid_here(dataset, gt.disp.data()[i], m.as_ref().map(|m| m[i])))
                .collect();
            per.push(image_metrics(pred.data(), gt.disp.data(), &valid));
        }
        let n_total: usize = per.iter().map(|p| p.3).sum();
        let mean =
            |f: &dyn Fn(&ImageMetrics) -> f64| per.iter().map(f).sum::<f64>() / per.len() as f64;
        let pooled = |f: &dyn Fn(&ImageMetrics) -> f64| {
            per.iter().map(|p| f(p) * p.3 as f64).sum::<f64>() / n_total as f64
        };
        let per_image_outliers = matches!(dataset, Dataset::Middlebury | Dataset::Eth3d);
        let outlier = |f: &dyn Fn(&ImageMetrics) -> f64| {
            if per_image_outliers {
                mean(f)
            } else {
                pooled(f)
            }
        };
        let want = [
            ("epe", mean(&|p| p.0)),
            ("bad1", outlier(&|p| p.1[0])),
            ("bad2", outlier(&|p| p.1[1])),
            ("bad3", outlier(&|p| p.1[2])),
            ("d1", outlier(&|p| p.2)),
        ];
        for (key, w) in want {
            let got = json[key]
                .as_f64()
                .unwrap_or_else(|| panic!("{dataset}: no {key} in {json}"));
            assert!(
                (got - w).abs() <= 1e-9 * w.abs().max(1.0),
                "{dataset} {key}: printed {got}, recomputed {w}"
            );
        }
        assert_eq!(
            json["valid_pixels"].as_u64().unwrap() as usize,
            n_total,
            "{dataset}"
        );
        assert_eq!(json["images"], samples.len());
        assert!(
            per.iter().all(|p| p.3 > 0),
            "{dataset}: every image has valid pixels"
        );
        // The two samples differ in their valid counts, so that the test tells per-image from
        // pooled averaging apart.
        assert_ne!(per[0].3, per[1].3, "{dataset}");
        assert!(
            (mean(&|p| p.0) - pooled(&|p| p.0)).abs() > 1e-6,
            "{dataset}: EPE aggregations coincide"
        );
        let differs = (0..4).any(|k| {
            let f = |p: &ImageMetrics| if k < 3 { p.1[k] } else { p.2 };
            (mean(&f) - pooled(&f)).abs() > 1e-6
        });
        assert!(
            differs,
            "{dataset}: the outlier aggregations coincide on this data"
        );
    }
}

// ---- training loader -----------------------------------------------------------------------

/// The training loader (issue 7, item 2) on the trees above: SceneFlow's TRAIN split (dense
/// augmentor) and KITTI 2012 + 2015 in one root (sparse augmentor) give batches of the crop size
/// whose pixels and ground truth come from the files; a step's batch is the same every time it
/// is asked for and with 1 or 2 threads, and steps differ.
#[test]
fn training_batches_come_from_the_dataset_trees_reproducibly() {
    use dmio::train::source::{BatchSource, DatasetSource};
    for (name, trees) in [
        ("sceneflow", vec![Dataset::SceneFlow]),
        ("kitti", vec![Dataset::Kitti2012, Dataset::Kitti2015]),
    ] {
        let dir = tempfile::tempdir().unwrap();
        for d in &trees {
            build(*d, dir.path());
        }
        let source = DatasetSource::open(name, dir.path(), (32, 32), 5, 3).unwrap();
        let expected_pairs = if name == "sceneflow" { 3 } else { 4 };
        assert_eq!(source.samples.len(), expected_pairs, "{name}");
        let in_pool = |n: usize, f: &(dyn Fn() -> dmio::train::source::Batch + Sync)| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
                .install(f)
        };
        let one = in_pool(1, &|| source.batch(1).unwrap());
        let two = in_pool(2, &|| source.batch(1).unwrap());
        assert!(one == two, "{name}: batch depends on the thread count");
        assert!(one == source.batch(1).unwrap(), "{name}: not reproducible");
        assert!(
            one != source.batch(2).unwrap(),
            "{name}: steps 1 and 2 are equal"
        );
        assert_eq!(one.left.shape(), &[3, 3, 32, 32]);
        assert_eq!(one.disparity.shape(), &[3, 1, 32, 32]);
        let valid = one.valid.data().iter().filter(|v| **v > 0.5).count();
        assert!(valid > 0, "{name}: no valid ground truth in the batch");
        assert!(one.left.data().iter().all(|v| (0.0..=255.0).contains(v)));
        // Sparse KITTI carries the nearest-filled ground truth (spec §18.6): equal to the sparse
        // values where those are valid, and valid everywhere in a sample with any valid pixel.
        match (name, &one.filled) {
            ("sceneflow", None) => {}
            ("kitti", Some((filled, filled_valid))) => {
                let it = one.disparity.data().iter().zip(one.valid.data());
                for (i, (&d, &v)) in it.enumerate() {
                    if v > 0.5 {
                        assert_eq!(
                            filled.data()[i],
                            d,
                            "kitti: filled differs at a valid pixel"
                        );
                    }
                }
                let hw = 32 * 32;
                for b in 0..3 {
                    let any = one.valid.data()[b * hw..(b + 1) * hw]
                        .iter()
                        .any(|v| *v > 0.5);
                    let all = filled_valid.data()[b * hw..(b + 1) * hw]
                        .iter()
                        .all(|v| *v == 1.0);
                    assert_eq!(any, all, "kitti: sample {b} filled validity");
                }
            }
            (n, f) => panic!("{n}: filled ground truth {:?}", f.is_some()),
        }
    }
}

/// Neither KITTI tree under the root: the error names the folder.
#[test]
fn a_kitti_root_without_either_tree_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let err = dmio::train::source::DatasetSource::open("kitti", dir.path(), (32, 32), 0, 1)
        .err()
        .expect("an empty root is an error");
    assert!(
        err.to_string().contains(&dir.path().display().to_string()),
        "{err}"
    );
}
