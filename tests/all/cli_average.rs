//! `dmio average`: the weight average of model files, checked against the mean computed here
//! from the files' own tensors, and its refusals (exit 2, no file written).

use dmio::dmio::config::Config;
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use std::path::Path;
use std::process::{Command, Output};

fn dmio(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dmio"))
        .arg("average")
        .args(args)
        .output()
        .unwrap()
}

fn saved(dir: &Path, name: &str, config: Config, seed: u64) -> std::path::PathBuf {
    let path = dir.join(name);
    Dmio::<f32>::new(config, seed).save(&path).unwrap();
    path
}

#[test]
fn every_weight_and_buffer_is_the_mean_of_the_files() {
    let dir = tempfile::tempdir().unwrap();
    let a = saved(dir.path(), "a.safetensors", Config::tiny(), 1);
    let b = saved(dir.path(), "b.safetensors", Config::tiny(), 2);
    let out = dir.path().join("mean.safetensors");
    let run = dmio(&[&a, &b, Path::new("--out"), &out]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );

    let state = |p: &Path| Dmio::<f32>::load(p, None).unwrap().state_dict();
    let (sa, sb, mean) = (state(&a), state(&b), state(&out));
    assert_eq!(
        mean.keys().collect::<Vec<_>>(),
        sa.keys().collect::<Vec<_>>()
    );
    let mut differing = 0;
    for (name, m) in &mean {
        let pairs = sa[name].data().iter().zip(sb[name].data());
        for (k, (&x, &y)) in pairs.enumerate() {
            let expected = ((x as f64 + y as f64) / 2.0) as f32;
            assert_eq!(m.data()[k].to_bits(), expected.to_bits(), "{name}[{k}]");
            differing += usize::from(x != y);
        }
    }
    // Two seeds give different weights, so the check above compared real means.
    assert!(
        differing > 1000,
        "only {differing} values differ between the seeds"
    );
}

#[test]
fn a_model_averaged_with_itself_is_the_same_file() {
    let dir = tempfile::tempdir().unwrap();
    let a = saved(dir.path(), "a.safetensors", Config::tiny(), 3);
    let out = dir.path().join("same.safetensors");
    assert!(dmio(&[&a, &a, &a, Path::new("--out"), &out])
        .status
        .success());
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&out).unwrap());
}

#[test]
fn models_of_another_config_or_missing_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = saved(dir.path(), "a.safetensors", Config::tiny(), 1);
    let wide = Config {
        max_disp: 64,
        ..Config::tiny()
    };
    let b = saved(dir.path(), "b.safetensors", wide, 1);
    let missing = dir.path().join("missing.safetensors");
    let out = dir.path().join("out.safetensors");
    let cases: [(&[&Path], &str); 3] = [
        (&[&a, &b], "b.safetensors: another config than"),
        (&[&a, &missing], "missing.safetensors"),
        (&[&a], "required"),
    ];
    for (models, needle) in cases {
        let mut args = models.to_vec();
        args.extend([Path::new("--out"), out.as_path()]);
        let run = dmio(&args);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(run.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains(needle), "{needle:?} not in {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!out.exists(), "a refused average wrote {}", out.display());
    }
}
