//! Configs: presets validate, round-trip through JSON, and bad JSON is rejected naming the field.

use dmio::dmio::bridge::Schedule;
use dmio::dmio::config::{Config, UpdateRule};

#[test]
fn presets_are_valid_and_round_trip_through_json() {
    for name in ["igev", "dmio", "tiny", "tiny-igev"] {
        let config = Config::preset(name).unwrap();
        config.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
        let text = config.to_json().to_string();
        assert_eq!(Config::from_json(&text).unwrap(), config, "{name}");
    }
    assert!(Config::preset("huge")
        .unwrap_err()
        .to_string()
        .contains("huge"));
}

#[test]
fn the_presets_differ_where_the_paper_says() {
    let (igev, dmio, tiny) = (Config::igev(), Config::dmio(), Config::tiny());
    assert_eq!(igev.update, UpdateRule::Residual);
    assert!(!igev.channel_attention && !igev.time_encoder && !igev.agent_attention);
    assert_eq!(dmio.update, UpdateRule::Bridge);
    assert!(dmio.channel_attention && dmio.smish && dmio.time_encoder && dmio.agent_attention);
    assert!(!dmio.ffn && !dmio.hide_free);
    assert_eq!(dmio.widths, igev.widths);
    assert_eq!(
        dmio.schedule,
        Schedule::Sigmoid {
            start: -3.0,
            end: 3.0,
            tau: 1.1
        }
    );
    assert_eq!(
        (dmio.train_iters, dmio.infer_iters, dmio.max_disp),
        (22, 32, 192)
    );
    // The ablation baseline: igev's switches at tiny's widths.
    let tiny_igev = Config::tiny_igev();
    assert_eq!(tiny_igev.widths, tiny.widths);
    assert_eq!(tiny_igev.max_disp, tiny.max_disp);
    assert_eq!(tiny_igev.update, UpdateRule::Residual);
    assert_eq!(tiny_igev.training, igev.training);
    assert!(!tiny_igev.channel_attention && !tiny_igev.time_encoder && !tiny_igev.agent_attention);
    assert_eq!(tiny.hidden(), 64);
    assert_eq!(tiny.disparity_levels(), 24);
}

/// Each kind of bad input is an error that names its field.
#[test]
fn bad_configs_name_the_field_at_fault() {
    let good = Config::tiny().to_json();
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut v = good.clone();
        f(&mut v);
        Config::from_json(&v.to_string()).unwrap_err()
    };
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit)> = vec![
        ("max_disp", Box::new(|v| v["max_disp"] = 100.into())),
        (
            "widths.heads",
            Box::new(|v| v["widths"]["heads"] = 5.into()),
        ),
        (
            "widths.stem",
            Box::new(|v| v["widths"]["stem"] = serde_json::json!([16])),
        ),
        (
            "ffn",
            Box::new(|v| {
                v["ffn"] = true.into();
                v["channel_attention"] = false.into();
            }),
        ),
        ("update", Box::new(|v| v["update"] = "residual".into())),
        (
            "schedule.tau",
            Box::new(|v| {
                v["schedule"].as_object_mut().unwrap().remove("tau");
            }),
        ),
        ("smish", Box::new(|v| v["smish"] = 1.into())),
        ("colour", Box::new(|v| v["colour"] = "blue".into())),
        (
            "widths.groups",
            Box::new(|v| v["widths"]["groups"] = 0.into()),
        ),
    ];
    for (field, change) in cases {
        let err = edit(&*change);
        assert_eq!(err.field, field, "{err}");
    }
    assert_eq!(Config::from_json("{not json").unwrap_err().field, "config");
}
