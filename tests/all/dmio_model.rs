//! The assembled network (spec §2): parameter counts of the presets against spec §20.1/§20.6 and
//! the independent PyTorch mirror, inference shapes with padding, and the loss on a training
//! forward.

use dmio::autograd::Tape;
use dmio::dmio::config::Config;
use dmio::dmio::inference::{crop, pad_replicate, padding};
use dmio::dmio::loss::total_loss;
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::Tensor;

/// IGEV: 12,598,114 (spec §20.1); DMIO: + 442,772 = 13,040,886 (§20.6); tiny: 3,569,302 (the
/// count printed by the PyTorch mirror, tests/reference/mirror, for config.md's tiny widths).
#[test]
fn parameter_counts_of_the_presets() {
    let count = |c: Config| Dmio::<f32>::new(c, 0).parameter_count();
    assert_eq!(count(Config::igev()), 12_598_114);
    assert_eq!(count(Config::dmio()), 13_040_886);
    assert_eq!(count(Config::tiny()), 3_569_302);
}

/// Every IGEV tensor name exists in DMIO with the same shape (DMIO only adds, §20.6), so IGEV
/// checkpoints warm-start DMIO by name.
#[test]
fn dmio_extends_igev_by_name() {
    let igev = Dmio::<f32>::new(Config::igev(), 0).state_dict();
    let dmio = Dmio::<f32>::new(Config::dmio(), 0).state_dict();
    for (name, t) in &igev {
        assert_eq!(dmio.get(name).map(|d| d.shape()), Some(t.shape()), "{name}");
    }
    assert!(dmio.len() > igev.len());
}

#[test]
fn padding_matches_igev_input_padder() {
    // Spec §4: KITTI 375×1242 → 384×1248, top 4, bottom 5, left 3, right 3.
    assert_eq!(padding(375, 1242), (4, 5, 3, 3));
    assert_eq!(padding(64, 128), (0, 0, 0, 0));
    let x = Tensor::from_fn(&[1, 1, 2, 3], |i| i as f64);
    let padded = pad_replicate(&x, (1, 0, 2, 1));
    assert_eq!(padded.shape(), [1, 1, 3, 6]);
    assert_eq!(&padded.data()[..6], &[0.0, 0.0, 0.0, 1.0, 2.0, 2.0]);
    assert_eq!(crop(&padded, (1, 0, 2, 1)).data(), x.data());
}

/// The tiny model end to end on a small pair: inference keeps the input size (padding and crop),
/// and the training forward gives finite losses whose backward reaches every module.
#[test]
fn tiny_model_runs_forward_and_backward() {
    let config = Config::tiny();
    let net = Dmio::<f32>::new(config.clone(), 1);
    let mut r = rng(2);
    let image = |r: &mut _| uniform::<f32>(&[1, 3, 64, 96], 0.0, 255.0, r);
    let (left, right) = (image(&mut r), image(&mut r));
    net.set_training(false);
    let out = net.infer(&left.clone(), &right.clone(), 2);
    assert_eq!(out.shape(), [1, 1, 64, 96]);
    assert!(out.data().iter().all(|v| v.is_finite()));

    net.set_training(true);
    net.freeze_batch_norms_2d();
    let gt = Tensor::full(&[1, 1, 64, 96], 10.0);
    let valid = Tensor::ones(&[1, 1, 64, 96]);
    let tape = Tape::new();
    let times = vec![vec![0.1], vec![0.6]];
    let fwd = net.train_forward(&tape, &left, &right, &gt, &valid, 2, &times);
    assert_eq!(fwd.disp_full.len(), 2);
    let loss = total_loss(&fwd.d0_full, &fwd.disp_full, &gt, &valid, config.max_disp);
    assert!(loss.total.value().item().is_finite());
    loss.total.backward();
    let params = net.parameters();
    let with_grad = params.iter().filter(|p| p.grad().is_some()).count();
    // The unused BatchNorm of conv1_up (spec §20.1) gets none; the zero-initialised time
    // projections receive gradient only once t_e is non-zero (§18.5), so they are exempt too.
    let missing: Vec<_> = params
        .iter()
        .filter(|p| p.grad().is_none())
        .map(|p| p.name().to_string())
        .filter(|n| !n.contains("conv1_up.bn") && !n.contains("time_proj"))
        .collect();
    assert!(
        missing.is_empty(),
        "{with_grad} with gradient; none for {missing:?}"
    );
}

/// Every state_dict key (parameters, buffers, both names of the aliased BatchNorms) and its
/// shape equals the independent PyTorch mirror's for the full-size `igev` and `dmio` presets
/// (`tests/fixtures/mirror/state_dict_shapes.json`, written by
/// `tests/reference/mirror/make_mirror_fixtures.py`, which asserts the spec's counts itself).
#[test]
fn every_name_and_shape_equals_the_mirror() {
    let path = dmio::check::default_fixture_dir()
        .join("mirror")
        .join("state_dict_shapes.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let tables: serde_json::Value = serde_json::from_str(&text).unwrap();
    for (preset, config) in [("igev", Config::igev()), ("dmio", Config::dmio())] {
        let ours: Vec<(String, Vec<usize>)> = Dmio::<f32>::new(config, 0)
            .state_dict()
            .into_iter()
            .map(|(k, v)| (k, v.shape().to_vec()))
            .collect();
        let theirs: Vec<(String, Vec<usize>)> = tables[preset]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| {
                let shape = v
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap() as usize);
                (k.clone(), shape.collect())
            })
            .collect();
        let missing: Vec<_> = theirs.iter().filter(|t| !ours.contains(t)).collect();
        let extra: Vec<_> = ours.iter().filter(|o| !theirs.contains(o)).collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "{preset}: missing {missing:?}, extra {extra:?}"
        );
        assert!(ours.len() > 500, "{preset}: {} keys", ours.len());
    }
}

/// A checkpoint carries its config: it loads without one being given, bit for bit; a bare
/// state_dict needs one; a bad config in the file is an error naming the field.
#[test]
fn checkpoints_carry_their_config() {
    use dmio::layers::checkpoint::save_checkpoint;
    let dir = std::env::temp_dir().join(format!("dmio-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut config = Config::tiny();
    config.infer_iters = 5;
    let net = Dmio::<f32>::new(config.clone(), 3);
    let path = dir.join("tiny.safetensors");
    net.save(&path).unwrap();
    let back = Dmio::<f32>::load(&path, None).unwrap();
    assert_eq!(back.config, config);
    for (k, v) in net.state_dict() {
        assert_eq!(v.data(), back.state_dict()[&k].data(), "{k}");
    }
    let bare = dir.join("bare.safetensors");
    save_checkpoint(&bare, &net, &Default::default()).unwrap();
    let load_err = |p: &std::path::Path, c: Option<Config>| match Dmio::<f32>::load(p, c) {
        Ok(_) => panic!("{} loaded", p.display()),
        Err(e) => e.to_string(),
    };
    let err = load_err(&bare, None);
    assert!(err.contains("no config"), "{err}");
    assert!(Dmio::<f32>::load(&bare, Some(config.clone())).is_ok());
    let wrong = load_err(&bare, Some(Config::igev()));
    assert!(wrong.contains("has shape"), "{wrong}");
    let mut json = config.to_json();
    json["widths"]["heads"] = 5.into();
    let meta = [("config".to_string(), json.to_string())].into();
    let bad = dir.join("bad.safetensors");
    save_checkpoint(&bad, &net, &meta).unwrap();
    let err = load_err(&bad, None);
    assert!(err.contains("widths.heads"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}
