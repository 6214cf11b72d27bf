//! The training loop (issue 7, item 4): a run resumed from a checkpoint ends with the weights of
//! the uninterrupted run, bit for bit — also after a kill that left curve rows past the last
//! checkpoint — and a non-finite loss stops the run with its step before anything is written.

use dmio::layers::Module;
use dmio::tensor::random::{derive_seed, rng, uniform};
use dmio::tensor::Tensor;
use dmio::train::args::TrainArgs;
use dmio::train::run::{run, Event, Outcome, RunOptions, ValidationSet};
use dmio::train::source::{Batch, BatchSource};
use dmio::train::state::load_state;
use dmio::train::trainer::Trainer;
use dmio::train::TrainError;
use std::path::Path;
use std::sync::atomic::AtomicBool;

/// Random-dot pairs with a constant disparity per sample, a pure function of the step. With
/// `poison_at`, that step's left image is NaN.
struct RandomDots {
    crop: (usize, usize),
    batch: usize,
    poison_at: Option<u64>,
}

impl BatchSource for RandomDots {
    fn batch(&self, step: u64) -> Result<Batch, TrainError> {
        let (h, w) = self.crop;
        let b = self.batch;
        let mut r = rng(derive_seed(5, &[step]));
        let right = uniform::<f32>(&[b, 3, h, w], 0.0, 255.0, &mut r);
        let d = 3 + (step % 5) as usize;
        let mut left = Tensor::from_fn(&[b, 3, h, w], |i| match i % w >= d {
            true => right.data()[i - d],
            false => 128.0,
        });
        if self.poison_at == Some(step) {
            left = Tensor::full(left.shape(), f32::NAN);
        }
        Ok(Batch {
            left,
            right,
            disparity: Tensor::full(&[b, 1, h, w], d as f32),
            valid: Tensor::ones(&[b, 1, h, w]),
            filled: None,
        })
    }
}

fn args() -> TrainArgs {
    TrainArgs {
        steps: 6,
        batch: 1,
        crop: (32, 64),
        iters: 2,
        seed: 11,
        lr: 1e-3,
        ..TrainArgs::new("tiny")
    }
}

fn source(poison_at: Option<u64>) -> RandomDots {
    RandomDots {
        crop: (32, 64),
        batch: 1,
        poison_at,
    }
}

fn options(stop_at: Option<u64>) -> RunOptions {
    RunOptions {
        checkpoint_every: 2,
        validate_every: 0,
        validate_iters: 2,
        validate_scenes: 1,
        stop_at,
    }
}

fn go(trainer: &mut Trainer, dir: &Path, stop_at: Option<u64>) -> Result<Outcome, TrainError> {
    let never = AtomicBool::new(false);
    run(
        trainer,
        &source(None),
        &[],
        dir,
        &options(stop_at),
        &never,
        &mut |_: Event| {},
    )
}

fn bits(trainer: &Trainer) -> Vec<(String, Vec<u32>)> {
    bits_of(&trainer.net)
}

/// A 2-step run in `dir`; its model file, for a stage to start from.
fn first_stage(dir: &Path) -> std::path::PathBuf {
    let mut first = Trainer::new(args()).unwrap();
    go(&mut first, dir, Some(2)).unwrap();
    dir.join("model.safetensors")
}

fn bits_of(net: &dmio::dmio::model::Dmio<f32>) -> Vec<(String, Vec<u32>)> {
    net.state_dict()
        .into_iter()
        .map(|(k, v)| (k, v.data().iter().map(|x| x.to_bits()).collect()))
        .collect()
}

fn steps_in_curve(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("train.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

/// 6 steps straight; 3 + resume + 3; and a run "killed" after step 4's curve row but before its
/// checkpoint (state at step 2 from the stretch that paused there, curve rows 0–3) that resumes
/// from the state: all three end with bit-identical weights, and the curves list each step once.
#[test]
fn a_resumed_run_ends_with_the_weights_of_the_uninterrupted_run() {
    let straight_dir = tempfile::tempdir().unwrap();
    let mut straight = Trainer::new(args()).unwrap();
    assert_eq!(
        go(&mut straight, straight_dir.path(), None),
        Ok(Outcome::Finished)
    );

    let resumed_dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(args()).unwrap();
    assert_eq!(
        go(&mut first, resumed_dir.path(), Some(3)),
        Ok(Outcome::Paused)
    );
    drop(first);
    let mut second = load_state(&resumed_dir.path().join("state.safetensors")).unwrap();
    assert_eq!(second.steps_done(), 3);
    assert_eq!(
        go(&mut second, resumed_dir.path(), None),
        Ok(Outcome::Finished)
    );
    assert!(bits(&straight) == bits(&second), "3 + 3 differs from 6");
    assert_eq!(
        steps_in_curve(resumed_dir.path()),
        (0..6).collect::<Vec<_>>()
    );

    // The kill: a state at step 2 next to a curve that already has rows 0..=3.
    let killed_dir = tempfile::tempdir().unwrap();
    let mut early = Trainer::new(args()).unwrap();
    go(&mut early, killed_dir.path(), Some(2)).unwrap();
    let state_at_2 = std::fs::read(killed_dir.path().join("state.safetensors")).unwrap();
    go(&mut early, killed_dir.path(), Some(4)).unwrap();
    std::fs::write(killed_dir.path().join("state.safetensors"), state_at_2).unwrap();
    assert_eq!(steps_in_curve(killed_dir.path()), vec![0, 1, 2, 3]);
    let mut after_kill = load_state(&killed_dir.path().join("state.safetensors")).unwrap();
    assert_eq!(after_kill.steps_done(), 2);
    go(&mut after_kill, killed_dir.path(), None).unwrap();
    assert!(
        bits(&straight) == bits(&after_kill),
        "resume after the kill differs"
    );
    assert_eq!(
        steps_in_curve(killed_dir.path()),
        (0..6).collect::<Vec<_>>()
    );
    assert!(killed_dir.path().join("curve.png").exists());
    assert!(killed_dir.path().join("model.safetensors").exists());
}

/// The steps at which a 6-step run validates, run straight or paused at `pause`, with
/// `validate_every` = 4 and one validation set (a pair of the training source's kind).
fn validated_steps(pause: Option<u64>) -> Vec<u64> {
    let dir = tempfile::tempdir().unwrap();
    let sets = [ValidationSet {
        name: "dots".into(),
        pairs: vec![source(None).batch(100).unwrap()],
    }];
    let never = AtomicBool::new(false);
    let mut steps = Vec::new();
    let mut trainer = Trainer::new(args()).unwrap();
    for stop_at in pause.map(Some).into_iter().chain([None]) {
        let options = RunOptions {
            validate_every: 4,
            ..options(stop_at)
        };
        let mut record = |e: Event| {
            if let Event::Validation(v) = e {
                steps.push(v.step);
            }
        };
        let src = source(None);
        run(
            &mut trainer,
            &src,
            &sets,
            dir.path(),
            &options,
            &never,
            &mut record,
        )
        .unwrap();
    }
    steps
}

/// A run validates at its start, every `validate_every` steps and after its last step, also
/// when that is not a multiple of `validate_every` (6 with 4 here); a pause (`stop_at`) adds
/// no validation, so the paused run validates where the straight one does.
#[test]
fn a_run_validates_after_its_last_step() {
    assert_eq!(validated_steps(None), [0, 4, 6]);
    assert_eq!(validated_steps(Some(5)), [0, 4, 6]);
}

/// A NaN input at step 3 makes the loss NaN: the run stops with an error naming step 3, and the
/// checkpoint on disk is still the one written after step 2, byte for byte.
#[test]
fn a_non_finite_loss_stops_the_run_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let mut trainer = Trainer::new(args()).unwrap();
    let never = AtomicBool::new(false);
    let go = |trainer: &mut Trainer, stop_at| {
        run(
            trainer,
            &source(Some(3)),
            &[],
            dir.path(),
            &options(stop_at),
            &never,
            &mut |_: Event| {},
        )
    };
    go(&mut trainer, Some(2)).unwrap();
    let state = std::fs::read(dir.path().join("state.safetensors")).unwrap();
    let model = std::fs::read(dir.path().join("model.safetensors")).unwrap();
    let before = bits(&trainer);
    let err = go(&mut trainer, None).unwrap_err();
    assert_eq!(
        err,
        TrainError::NotFinite {
            step: 3,
            what: "loss"
        }
    );
    assert!(err.to_string().contains("step 3"), "{err}");
    assert_eq!(trainer.steps_done(), 3, "step 2 ran, step 3 did not");
    assert!(bits(&trainer) != before);
    // Step 2 ran after the checkpoint but no checkpoint was due (every 2 steps); nothing new.
    assert_eq!(
        std::fs::read(dir.path().join("state.safetensors")).unwrap(),
        state
    );
    assert_eq!(
        std::fs::read(dir.path().join("model.safetensors")).unwrap(),
        model
    );
    assert_eq!(steps_in_curve(dir.path()), vec![0, 1, 2]);
}

/// `--training-mode` and `--reproject` reach the network's config, survive a checkpoint, and
/// change what is trained: one step of the same batch gives another loss in each mode (the
/// teacher-forced iterations see the bridge state, the self-fed ones the previous prediction).
#[test]
fn the_training_mode_is_a_setting_of_the_run() {
    use dmio::dmio::config::TrainingMode;
    let with = |training, reproject| TrainArgs {
        training: Some(training),
        reproject: Some(reproject),
        ..args()
    };
    let mut forced = Trainer::new(with(TrainingMode::TeacherForced, false)).unwrap();
    let mut fed = Trainer::new(with(TrainingMode::SelfFed, true)).unwrap();
    assert_eq!(fed.net.config.training, TrainingMode::SelfFed);
    assert!(fed.net.config.reproject);
    assert_eq!(forced.net.config.training, TrainingMode::TeacherForced);
    let batch = source(None).batch(0).unwrap();
    let (a, b) = (
        forced.step(&batch).unwrap().loss,
        fed.step(&batch).unwrap().loss,
    );
    assert_ne!(a, b, "the two modes gave the same loss {a}");

    let dir = tempfile::tempdir().unwrap();
    let mut fed = Trainer::new(with(TrainingMode::SelfFed, true)).unwrap();
    go(&mut fed, dir.path(), Some(2)).unwrap();
    let resumed = load_state(&dir.path().join("state.safetensors")).unwrap();
    assert_eq!(resumed.args, fed.args);
    assert_eq!(resumed.net.config.training, TrainingMode::SelfFed);
    assert!(resumed.net.config.reproject);

    // The residual baseline has no bridge state to feed.
    let baseline = TrainArgs {
        training: Some(TrainingMode::TeacherForced),
        ..TrainArgs::new("tiny-igev")
    };
    let err = Trainer::new(baseline).err().expect("teacher-forced igev");
    assert!(err.to_string().contains("no bridge"), "{err}");
}

/// A fine-tuning stage (`init`): the network starts from the given model file's weights (not
/// the seeded ones), a file of another config is refused, and the stage's settings — its scene
/// layout and where it started — survive a checkpoint. Settings written before these fields
/// existed read back as the default layout and a seeded start.
#[test]
fn a_fine_tuning_stage_starts_from_the_given_weights() {
    use dmio::dmio::model::Dmio;
    use dmio::train::args::SceneLayout;
    let dir = tempfile::tempdir().unwrap();
    let weights = first_stage(dir.path());
    let stage_args = TrainArgs {
        seed: 12,
        init: Some(weights.clone()),
        scenes: SceneLayout {
            background_depth: 1.0,
            shape_radius: (0.1, 0.7),
            shape_aspect: (0.1, 0.9),
            supersample: 2,
            upscaled: 2,
            noise_contrast: (0.0, 0.5),
            disparity: (2.0, 120.0),
        },
        ..args()
    };
    let stage = Trainer::new(stage_args.clone()).unwrap();
    let expected = Dmio::<f32>::load(&weights, None).unwrap();
    let start = bits(&stage);
    assert_eq!(start.len(), expected.state_dict().len());
    for ((name, got), (key, want)) in start.iter().zip(&expected.state_dict()) {
        let want: Vec<u32> = want.data().iter().map(|v| v.to_bits()).collect();
        assert!(name == key && *got == want, "{name} is not the file's");
    }
    assert_ne!(
        start,
        bits(
            &Trainer::new(TrainArgs {
                init: None,
                ..stage_args.clone()
            })
            .unwrap()
        )
    );

    let other = TrainArgs {
        iters: 3,
        ..stage_args.clone()
    };
    let err = Trainer::new(other).err().expect("a config that differs");
    assert!(err.to_string().contains("config differs"), "{err}");

    let back = TrainArgs::from_json(&stage_args.to_json()).unwrap();
    assert_eq!(back, stage_args);
    let mut older = stage_args.to_json();
    let scenes = older["scenes"].as_object_mut().unwrap();
    assert!(scenes.remove("supersample").is_some());
    assert!(scenes.remove("upscaled").is_some());
    assert!(scenes.remove("shape_aspect").is_some());
    assert!(scenes.remove("noise_contrast").is_some());
    let back = TrainArgs::from_json(&older).unwrap();
    assert_eq!(back.scenes.supersample, 1);
    assert_eq!(back.scenes.upscaled, 1);
    assert_eq!(
        back.scenes.shape_aspect,
        SceneLayout::default().shape_aspect
    );
    assert_eq!(
        back.scenes.noise_contrast,
        SceneLayout::default().noise_contrast
    );
    let mut old = args().to_json();
    let fields = old.as_object_mut().unwrap();
    fields.remove("scenes");
    fields.remove("init");
    fields.remove("reinit");
    fields.remove("freeze");
    fields.remove("context_batch_stats");
    fields.remove("matching_loss");
    fields.remove("refinement");
    fields.remove("refinement_radius");
    fields.remove("refinement_passes");
    fields.remove("freeze_statistics");
    fields.remove("volume_depths");
    fields.remove("loss_max_disp");
    assert_eq!(TrainArgs::from_json(&old).unwrap(), args());
}

/// Scenes that follow the volume's depth (`scenes_follow_depth`): a step's loss bound is its
/// depth (or `loss_max_disp` scaled by it), its scenes' disparities the layout's scaled by it, and
/// a step at the config's own depth is the step without the setting, bit for bit; it needs
/// `volume_depths`, and reads back from its JSON and as off from a JSON written before it.
#[test]
fn a_run_can_deepen_its_scenes_with_its_volumes() {
    use dmio::data::{Photos, SceneGenerator, SceneParams};
    use dmio::train::source::DepthScaledSource;
    let own = Trainer::new(args()).unwrap().net.config.max_disp;
    let follow = TrainArgs {
        volume_depths: vec![own, 2 * own],
        scenes_follow_depth: true,
        ..args()
    };
    assert_eq!(TrainArgs::from_json(&follow.to_json()).unwrap(), follow);
    let mut old = follow.to_json();
    old.as_object_mut().unwrap().remove("scenes_follow_depth");
    assert!(!TrainArgs::from_json(&old).unwrap().scenes_follow_depth);
    let lonely = TrainArgs {
        scenes_follow_depth: true,
        ..args()
    };
    let err = lonely.validate().unwrap_err();
    assert!(err.contains("needs --volume-depths"), "{err}");

    let steps: Vec<u64> = (0..40).collect();
    let deep = |step: &&u64| follow.volume_depth(own, **step) == 2 * own;
    let (deep_steps, own_steps): (Vec<&u64>, Vec<&u64>) = steps.iter().partition(deep);
    assert!(!deep_steps.is_empty() && !own_steps.is_empty());
    for &step in &steps {
        assert_eq!(follow.loss_depth(own, step), follow.volume_depth(own, step));
        assert_eq!(args().loss_depth(own, step), own);
        let wider = TrainArgs {
            loss_max_disp: Some(120),
            ..follow.clone()
        };
        let want = 120 * follow.volume_depth(own, step) / own;
        assert_eq!(wider.loss_depth(own, step), want);
    }

    let generator = |scale: f64| {
        let params = SceneParams {
            disparity: (1.0 * scale, 80.0 * scale),
            ..follow.scenes.params(32, 256)
        };
        SceneGenerator::new(params, Photos::none()).unwrap()
    };
    let source = DepthScaledSource {
        generators: vec![(own, generator(1.0)), (2 * own, generator(2.0))],
        args: follow.clone(),
        own_depth: own,
    };
    let deepest = |step: u64| {
        let batch = source.batch(step).unwrap();
        batch.disparity.data().iter().fold(0f32, |m, &d| m.max(d))
    };
    let deep_max = deep_steps.iter().map(|&&s| deepest(s)).fold(0f32, f32::max);
    let own_max = own_steps.iter().map(|&&s| deepest(s)).fold(0f32, f32::max);
    assert!(own_max <= 80.0, "{own_max}");
    assert!(80.0 < deep_max && deep_max <= 160.0, "{deep_max}");

    // A seed whose first step is at the config's depth: that step, with and without following.
    let seed = (11..).find(|&seed| {
        TrainArgs {
            seed,
            ..follow.clone()
        }
        .volume_depth(own, 0)
            == own
    });
    let follow_own = TrainArgs {
        seed: seed.unwrap(),
        ..follow.clone()
    };
    let batch = source.batch(0).unwrap();
    let first_step = |args: TrainArgs| {
        let mut t = Trainer::new(args).unwrap();
        let stats = t.step(&batch).unwrap();
        (stats.loss.to_bits(), bits(&t))
    };
    let plain = TrainArgs {
        scenes_follow_depth: false,
        ..follow_own.clone()
    };
    assert!(
        first_step(follow_own) == first_step(plain),
        "following changed a step at the config's depth"
    );
}

/// Scenes deeper than the preset (`SceneLayout::disparity`, `loss_max_disp`): the scenes' ground
/// truth spans the range asked for, beyond the preset's `max_disp`; the loss counts the pixels
/// beyond it only with `loss_max_disp`, and `loss_max_disp` at the preset's depth is the step
/// without it, bit for bit; the settings read back from their JSON, and from a JSON written
/// before they existed.
#[test]
fn a_run_can_train_on_scenes_deeper_than_its_preset() {
    use dmio::data::{Photos, SceneGenerator};
    let own = Trainer::new(args()).unwrap().net.config.max_disp;
    let mut deep = args();
    deep.scenes.disparity = (1.0, 150.0);
    deep.loss_max_disp = Some(192);
    assert_eq!(TrainArgs::from_json(&deep.to_json()).unwrap(), deep);
    let mut old = deep.to_json();
    old["scenes"].as_object_mut().unwrap().remove("disparity");
    old.as_object_mut().unwrap().remove("loss_max_disp");
    assert_eq!(TrainArgs::from_json(&old).unwrap(), args());

    let params = deep.scenes.params(96, 320);
    assert_eq!(params.disparity, (1.0, 150.0));
    let scenes = SceneGenerator::new(params, Photos::none()).unwrap();
    let deepest = (0..8)
        .map(|i| {
            scenes
                .scene(3, i)
                .disparity
                .data()
                .iter()
                .fold(0f32, |m, &d| m.max(d))
        })
        .fold(0f32, f32::max);
    assert!(
        own as f32 <= deepest && deepest <= 150.0,
        "deepest ground truth {deepest}"
    );

    // The left half of the crop at 50 px, the right half beyond the preset's depth.
    let mut batch = source(None).batch(0).unwrap();
    let (h, w) = (32, 64);
    let beyond = (own + 20) as f32;
    batch.disparity = Tensor::from_fn(&[1, 1, h, w], |i| match i % w < w / 2 {
        true => 50.0,
        false => beyond,
    });
    let one_step = |loss_max_disp: Option<usize>| {
        let mut t = Trainer::new(TrainArgs {
            loss_max_disp,
            ..args()
        })
        .unwrap();
        let stats = t.step(&batch).unwrap();
        (stats, bits(&t))
    };
    let (plain, plain_weights) = one_step(None);
    let (same, same_weights) = one_step(Some(own));
    assert_eq!(plain.loss.to_bits(), same.loss.to_bits());
    assert!(
        plain_weights == same_weights,
        "the preset's depth changed the step"
    );
    let (deeper, _) = one_step(Some(192));
    // Counting the far half raises the error: the network starts near 0 px, not near 116.
    assert!(
        deeper.epe > plain.epe + 10.0,
        "{} {}",
        deeper.epe,
        plain.epe
    );
}

/// `volume_depths`: each step builds its cost volume at one of them, drawn from the seed (each is
/// drawn, nothing else is); a step at the config's own depth is the step without the setting, bit
/// for bit, and a step at another depth is not; after a step the network's volume has the
/// config's depth again; a run that pauses and resumes ends with the weights of the uninterrupted
/// run; the settings read back from their JSON.
#[test]
fn a_run_can_build_its_cost_volumes_at_several_depths() {
    let choices = vec![64, 128, 192];
    let several = TrainArgs {
        steps: 4,
        volume_depths: choices.clone(),
        ..args()
    };
    assert_eq!(TrainArgs::from_json(&several.to_json()).unwrap(), several);
    let plain = Trainer::new(args()).unwrap();
    let drawing = Trainer::new(several.clone()).unwrap();
    let drawn: Vec<usize> = (0..60).map(|s| drawing.volume_depth(s)).collect();
    assert!(choices.iter().all(|m| drawn.contains(m)), "{drawn:?}");
    assert!(drawn.iter().all(|m| choices.contains(m)), "{drawn:?}");
    let own = plain.net.config.max_disp;
    assert!((0..60).all(|s| plain.volume_depth(s) == own));

    let one_step = |volume_depths: Vec<usize>| {
        let mut t = Trainer::new(TrainArgs {
            volume_depths,
            ..args()
        })
        .unwrap();
        let stats = t.step(&source(None).batch(0).unwrap()).unwrap();
        let levels = t.net.aggregation.levels();
        (stats, bits(&t), levels)
    };
    let (stats, weights, levels) = one_step(Vec::new());
    let (same_stats, same_weights, _) = one_step(vec![own]);
    assert_eq!(stats.loss.to_bits(), same_stats.loss.to_bits());
    assert!(
        weights == same_weights,
        "the config's own depth changed the step"
    );
    let (deeper_stats, _, deeper_levels) = one_step(vec![2 * own]);
    assert_ne!(stats.loss, deeper_stats.loss);
    assert_eq!((levels, deeper_levels), (own / 4, own / 4));

    let straight_dir = tempfile::tempdir().unwrap();
    let mut straight = Trainer::new(several.clone()).unwrap();
    assert_eq!(
        go(&mut straight, straight_dir.path(), None),
        Ok(Outcome::Finished)
    );
    let paused_dir = tempfile::tempdir().unwrap();
    let mut paused = Trainer::new(several.clone()).unwrap();
    assert_eq!(
        go(&mut paused, paused_dir.path(), Some(2)),
        Ok(Outcome::Paused)
    );
    drop(paused);
    let mut resumed = load_state(&paused_dir.path().join("state.safetensors")).unwrap();
    assert_eq!(resumed.args, several);
    assert_eq!(
        go(&mut resumed, paused_dir.path(), None),
        Ok(Outcome::Finished)
    );
    assert!(
        bits(&straight) == bits(&resumed),
        "resuming changed the weights"
    );

    let shallow = TrainArgs {
        volume_depths: vec![96, 40],
        ..args()
    };
    let err = shallow.validate().unwrap_err();
    assert!(err.contains("--volume-depths 40"), "{err}");
}

/// `refinement` with `init` from a network without one: every tensor of the file is kept, the
/// refinement starts as a seeded run of the stage's seed starts it (bit for bit); with the rest
/// frozen and `freeze_statistics`, training moves the refinement alone, running statistics
/// included; the run resumes with it, and its model file says so. A file whose refinement
/// differs from the settings' is refused; `freeze_statistics` without `freeze` too, and a run
/// with every module frozen stops at its first step. Its window and passes
/// (`refinement_radius`, `refinement_passes`) may differ from the file's, and need a refinement.
#[test]
fn a_stage_can_add_a_refinement_to_a_trained_network() {
    use dmio::dmio::model::Dmio;
    let dir = tempfile::tempdir().unwrap();
    let weights = first_stage(dir.path());
    let modules: Vec<String> = Dmio::<f32>::load(&weights, None)
        .unwrap()
        .state_dict()
        .into_keys()
        .map(|k| k.split('.').next().unwrap().to_string())
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let stage_args = TrainArgs {
        seed: 12,
        steps: 4,
        init: Some(weights.clone()),
        refinement: 8,
        freeze: modules.clone(),
        freeze_statistics: true,
        ..args()
    };
    let all_modules = modules;
    let mut stage = Trainer::new(stage_args.clone()).unwrap();
    let file = bits_of(&Dmio::<f32>::load(&weights, None).unwrap());
    let seeded = bits_of(&Dmio::<f32>::new(stage.net.config.clone(), 12));
    let start = bits(&stage);
    assert_eq!(start.len(), seeded.len());
    assert!(start.len() > file.len());
    for (name, got) in &start {
        let want = match name.starts_with("refinement.") {
            true => &seeded.iter().find(|(k, _)| k == name).unwrap().1,
            false => &file.iter().find(|(k, _)| k == name).unwrap().1,
        };
        assert!(got == want, "{name} does not start where it should");
    }

    let stage_dir = tempfile::tempdir().unwrap();
    assert_eq!(
        go(&mut stage, stage_dir.path(), Some(2)),
        Ok(Outcome::Paused)
    );
    drop(stage);
    let mut resumed = load_state(&stage_dir.path().join("state.safetensors")).unwrap();
    assert_eq!(resumed.args, stage_args);
    assert_eq!(
        go(&mut resumed, stage_dir.path(), None),
        Ok(Outcome::Finished)
    );
    let end = bits(&resumed);
    let mut moved = Vec::new();
    for ((name, before), (_, after)) in start.iter().zip(&end) {
        if before != after {
            moved.push(name.clone());
        }
    }
    // With `freeze_statistics` nothing outside the refinement moves, the 3-D BatchNorms'
    // running statistics included (without it those move, as in every training step).
    assert!(
        moved.contains(&"refinement.head.weight".to_string()),
        "{moved:?}"
    );
    assert!(
        moved.iter().all(|n| n.starts_with("refinement.")),
        "{moved:?}"
    );
    let saved = Dmio::<f32>::load(stage_dir.path().join("model.safetensors"), None).unwrap();
    assert_eq!(saved.config.refinement, 8);

    // The refinement's window and passes may change from the file's: no weight depends on them.
    let widened = Trainer::new(TrainArgs {
        init: Some(stage_dir.path().join("model.safetensors")),
        refinement: 8,
        refinement_radius: 8,
        refinement_passes: 3,
        freeze: Vec::new(),
        ..args()
    })
    .unwrap();
    assert_eq!(widened.net.config.refinement_radius, 8);
    assert_eq!(widened.net.config.refinement_passes, 3);
    assert!(bits_of(&widened.net) == bits_of(&saved));

    // A wider refinement starts from the file's (its first 8 channels; `widened`, checked in
    // tests/all/dmio_refinement.rs), the rest of the network is the file's; a narrower one is
    // refused.
    let wider = |refinement| TrainArgs {
        init: Some(stage_dir.path().join("model.safetensors")),
        refinement,
        freeze: Vec::new(),
        ..args()
    };
    let grown = Trainer::new(wider(16)).unwrap().net.state_dict();
    let file = saved.state_dict();
    for (name, tensor) in &file {
        let got = &grown[name];
        match name.starts_with("refinement.") {
            true => assert!(
                got.len() > tensor.len() || name.ends_with("head.bias"),
                "{name}"
            ),
            false => assert!(got.data() == tensor.data(), "{name} is not the file's"),
        }
    }
    let head = grown["refinement.head.weight"].data();
    assert!(head[..8 * 9] == file["refinement.head.weight"].data()[..]);
    assert!(head[8 * 9..].iter().all(|&w| w == 0.0));
    let err = Trainer::new(wider(4)).err().expect("a narrower refinement");
    assert!(err.to_string().contains("config differs"), "{err}");
    let without_refinement = TrainArgs {
        refinement_radius: 8,
        ..args()
    };
    let err = Trainer::new(without_refinement)
        .err()
        .expect("a window without a refinement");
    assert!(err.to_string().contains("--refinement-radius"), "{err}");
    for (refinement, passes, problem) in [
        (0, 2, "needs --refinement"),
        (8, 0, "1 to 16"),
        (8, 17, "1 to 16"),
    ] {
        let bad = TrainArgs {
            refinement,
            refinement_passes: passes,
            ..args()
        };
        let err = Trainer::new(bad).err().expect("bad passes");
        let text = err.to_string();
        assert!(
            text.contains("--refinement-passes") && text.contains(problem),
            "{text}"
        );
    }
    // Everything frozen: the first step says so instead of training nothing.
    let all_frozen = TrainArgs {
        init: Some(weights.clone()),
        freeze: all_modules,
        ..args()
    };
    let mut all_frozen = Trainer::new(all_frozen).unwrap();
    let err = go(&mut all_frozen, tempfile::tempdir().unwrap().path(), None)
        .expect_err("nothing to train");
    assert!(err.to_string().contains("nothing would train"), "{err}");
    let nothing_frozen = TrainArgs {
        freeze_statistics: true,
        ..args()
    };
    let err = Trainer::new(nothing_frozen)
        .err()
        .expect("no module to keep");
    assert!(err.to_string().contains("--freeze-statistics"), "{err}");
}

/// `reinit` with `init`: the named modules start as a seeded run of the stage's seed starts them
/// (bit for bit), every other tensor as in the file; the setting survives a checkpoint; an
/// unknown module, or `reinit` without `init`, is refused.
#[test]
fn a_stage_can_restart_named_modules_from_its_seed() {
    use dmio::dmio::model::Dmio;
    let dir = tempfile::tempdir().unwrap();
    let weights = first_stage(dir.path());
    let stage_args = TrainArgs {
        seed: 12,
        init: Some(weights.clone()),
        reinit: vec!["update_block".into(), "context_zqr_convs".into()],
        ..args()
    };
    let stage = bits(&Trainer::new(stage_args.clone()).unwrap());
    let file = bits_of(&Dmio::<f32>::load(&weights, None).unwrap());
    let seeded = bits(
        &Trainer::new(TrainArgs {
            init: None,
            reinit: Vec::new(),
            ..stage_args.clone()
        })
        .unwrap(),
    );
    let (mut redrawn, mut kept) = (0, 0);
    for ((name, got), ((_, from_file), (_, from_seed))) in
        stage.iter().zip(file.iter().zip(&seeded))
    {
        let restarted = name.starts_with("update_block.") || name.starts_with("context_zqr_convs.");
        let want = if restarted { from_seed } else { from_file };
        assert!(
            got == want,
            "{name}: not the {} value",
            if restarted { "seeded" } else { "file's" }
        );
        // The two sources differ, so the comparison above tells them apart.
        if from_file != from_seed {
            *(if restarted { &mut redrawn } else { &mut kept }) += 1;
        }
    }
    assert!(redrawn > 10 && kept > 10, "redrawn {redrawn}, kept {kept}");
    assert_eq!(
        TrainArgs::from_json(&stage_args.to_json()).unwrap(),
        stage_args
    );

    let unknown = TrainArgs {
        reinit: vec!["update".into()],
        ..stage_args.clone()
    };
    let err = Trainer::new(unknown).err().expect("an unknown module");
    assert!(err.to_string().contains("--reinit update"), "{err}");
    let seeded_run = TrainArgs {
        init: None,
        ..stage_args
    };
    let err = Trainer::new(seeded_run).err().expect("reinit without init");
    assert!(err.to_string().contains("needs --init"), "{err}");
}

/// `freeze`: the named modules keep their initial values through the steps (a run paused and
/// resumed from its checkpoint included, whose optimiser state covers only the trained
/// parameters) while the others move; the setting survives a checkpoint; an unknown module is
/// refused.
#[test]
fn a_run_can_leave_named_modules_untrained() {
    let frozen = ["feature", "update_block"];
    let run_args = TrainArgs {
        steps: 4,
        freeze: frozen.iter().map(|m| m.to_string()).collect(),
        ..args()
    };
    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(run_args.clone()).unwrap();
    let start = bits(&first);
    assert_eq!(go(&mut first, dir.path(), Some(2)), Ok(Outcome::Paused));
    drop(first);
    let mut second = load_state(&dir.path().join("state.safetensors")).unwrap();
    assert_eq!(second.args, run_args);
    assert_eq!(go(&mut second, dir.path(), None), Ok(Outcome::Finished));
    let (mut kept, mut moved) = (0, 0);
    for ((name, before), (_, after)) in start.iter().zip(&bits(&second)) {
        let is_frozen = frozen.iter().any(|m| name.starts_with(&format!("{m}.")));
        if is_frozen {
            assert!(before == after, "{name} is frozen but moved");
            kept += 1;
        } else if before != after {
            moved += 1;
        }
    }
    assert!(kept > 50 && moved > 50, "kept {kept}, moved {moved}");

    let unknown = TrainArgs {
        freeze: vec!["features".into()],
        ..args()
    };
    let err = Trainer::new(unknown).err().expect("an unknown module");
    assert!(err.to_string().contains("--freeze features"), "{err}");
}

/// `context_batch_stats`: in training steps the context network's BatchNorms update their
/// running statistics (before a pause and after resuming from the checkpoint), while every other
/// 2-D BatchNorm stays frozen (IGEV's `freeze_bn`); without the setting no 2-D running statistic
/// moves, the 3-D ones move either way.
#[test]
fn a_run_can_let_the_context_network_normalise_with_batch_statistics() {
    let live = TrainArgs {
        steps: 4,
        context_batch_stats: true,
        ..args()
    };
    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(live.clone()).unwrap();
    let start = running_stats(&first);
    assert_eq!(go(&mut first, dir.path(), Some(2)), Ok(Outcome::Paused));
    let paused = running_stats(&first);
    drop(first);
    let mut second = load_state(&dir.path().join("state.safetensors")).unwrap();
    assert_eq!(second.args, live);
    assert_eq!(go(&mut second, dir.path(), None), Ok(Outcome::Finished));
    let end = running_stats(&second);
    let moved = |a: &[(String, Vec<u32>)], b: &[(String, Vec<u32>)], prefix: &str| {
        let pairs = a.iter().zip(b).filter(|((n, _), _)| n.starts_with(prefix));
        pairs.map(|((_, x), (_, y))| x != y).collect::<Vec<bool>>()
    };
    for (from, to) in [(&start, &paused), (&paused, &end)] {
        let cnet = moved(from, to, "cnet.");
        assert!(cnet.len() > 10 && cnet.iter().all(|&m| m), "{cnet:?}");
        let feature = moved(from, to, "feature.");
        assert!(
            !feature.is_empty() && feature.iter().all(|&m| !m),
            "{feature:?}"
        );
        assert!(moved(from, to, "cost_agg.").iter().any(|&m| m));
    }

    let frozen_dir = tempfile::tempdir().unwrap();
    let mut frozen = Trainer::new(TrainArgs { steps: 2, ..args() }).unwrap();
    let before = running_stats(&frozen);
    go(&mut frozen, frozen_dir.path(), None).unwrap();
    let after = running_stats(&frozen);
    assert!(moved(&before, &after, "cnet.").iter().all(|&m| !m));
    assert!(moved(&before, &after, "cost_agg.").iter().any(|&m| m));
}

/// The BatchNorm running means and variances of `trainer`'s network, as bits, by name.
fn running_stats(trainer: &Trainer) -> Vec<(String, Vec<u32>)> {
    let stats = |(name, _): &(String, Vec<u32>)| name.contains(".running_");
    bits(trainer).into_iter().filter(stats).collect()
}

/// `matching_loss`: with clipping out of the way (so that the step of one parameter depends on
/// its own gradient alone), one step with the matching loss moves the feature network and the
/// matching descriptors differently from one without it, and leaves every module that the
/// all-pairs correlation does not read (cost aggregation, context, update block) exactly where
/// the step without it leaves them. The weight survives a checkpoint; a negative one is refused.
#[test]
fn the_matching_loss_trains_only_what_the_correlation_reads() {
    let plain = TrainArgs {
        steps: 1,
        clip: 1e9,
        ..args()
    };
    let with = TrainArgs {
        matching_loss: 0.5,
        ..plain.clone()
    };
    let trained = |a: &TrainArgs| {
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(a.clone()).unwrap();
        go(&mut trainer, dir.path(), None).unwrap();
        let resumed = load_state(&dir.path().join("state.safetensors")).unwrap();
        assert_eq!(&resumed.args, a);
        bits(&trainer)
    };
    let (without, with_it) = (trained(&plain), trained(&with));
    let same = |prefix: &str| {
        let pairs = without.iter().zip(&with_it);
        let mut named = pairs.filter(|((n, _), _)| n.starts_with(prefix)).peekable();
        assert!(named.peek().is_some(), "no {prefix}");
        named.map(|((_, a), (_, b))| a == b).collect::<Vec<bool>>()
    };
    for moved in ["feature.", "desc."] {
        assert!(same(moved).iter().any(|&s| !s), "{moved} did not change");
    }
    for kept in ["cost_agg.", "cnet.", "update_block.", "spx_gru."] {
        assert!(same(kept).iter().all(|&s| s), "{kept} changed");
    }
    let negative = TrainArgs {
        matching_loss: -1.0,
        ..args()
    };
    let err = Trainer::new(negative).err().expect("a negative weight");
    assert!(err.to_string().contains("--matching-loss -1"), "{err}");
}
