//! A [`Config`] as JSON (stored in every checkpoint's metadata under `config`), read back
//! strictly: every field is required, unknown fields are errors, and each error names its field.

use super::bridge::{BridgeForm, Schedule};
use super::config::{Config, ConfigError, TrainingMode, UpdateRule, Widths};
use super::refinement::{DEFAULT_CANDIDATE_RADIUS, DEFAULT_PASSES};
use serde_json::{json, Map, Value};

fn bad(field: &str, problem: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.to_string(),
        problem: problem.into(),
    }
}

impl Config {
    /// The config as a JSON object (field names as the struct's).
    pub fn to_json(&self) -> Value {
        let w = &self.widths;
        let schedule = match self.schedule {
            Schedule::Linear => json!({"kind": "linear"}),
            Schedule::Sigmoid { start, end, tau } => {
                json!({"kind": "sigmoid", "start": start, "end": end, "tau": tau})
            }
        };
        let mut value = json!({
            "preset": self.preset,
            "channel_attention": self.channel_attention,
            "ffn": self.ffn,
            "smish": self.smish,
            "time_encoder": self.time_encoder,
            "agent_attention": self.agent_attention,
            "hide_free": self.hide_free,
            "update": match self.update { UpdateRule::Residual => "residual", UpdateRule::Bridge => "bridge" },
            "bridge": match self.bridge { BridgeForm::Linear => "linear", BridgeForm::SquareRoot => "square_root" },
            "schedule": schedule,
            "training": match self.training {
                TrainingMode::TeacherForced => "teacher_forced",
                TrainingMode::SelfFed => "self_fed",
            },
            "reproject": self.reproject,
            "train_iters": self.train_iters,
            "infer_iters": self.infer_iters,
            "max_disp": self.max_disp,
            "widths": {
                "mobilenet_multiplier": w.mobilenet_multiplier,
                "stem": w.stem,
                "groups": w.groups,
                "context": w.context,
                "motion": w.motion,
                "head": w.head,
                "mask": w.mask,
                "spx4": w.spx4,
                "heads": w.heads,
                "agent_grid": w.agent_grid,
                "time_hidden": w.time_hidden,
            },
        });
        // Written only when on (or not the default), so that a config without them reads (and
        // writes) as it always did.
        if self.refinement > 0 {
            value["refinement"] = json!(self.refinement);
        }
        if self.refinement_radius != DEFAULT_CANDIDATE_RADIUS {
            value["refinement_radius"] = json!(self.refinement_radius);
        }
        if self.refinement_passes != DEFAULT_PASSES {
            value["refinement_passes"] = json!(self.refinement_passes);
        }
        value
    }

    /// Reads and validates a config written by [`Config::to_json`]. Every field is required but
    /// `refinement`, which is absent when 0, `refinement_radius`, absent when 4, and
    /// `refinement_passes`, absent when 1.
    pub fn from_json(text: &str) -> Result<Self, ConfigError> {
        let value: Value =
            serde_json::from_str(text).map_err(|e| bad("config", format!("not JSON: {e}")))?;
        let mut top = Fields::new(&value, "")?;
        let widths_value = top.take("widths")?;
        let mut widths = Fields::new(&widths_value, "widths.")?;
        let w = Widths {
            mobilenet_multiplier: widths.float("mobilenet_multiplier")?,
            stem: widths.array("stem")?,
            groups: widths.count("groups")?,
            context: widths.array("context")?,
            motion: widths.count("motion")?,
            head: widths.count("head")?,
            mask: widths.count("mask")?,
            spx4: widths.count("spx4")?,
            heads: widths.count("heads")?,
            agent_grid: widths.count("agent_grid")?,
            time_hidden: widths.count("time_hidden")?,
        };
        widths.finish()?;
        let schedule_value = top.take("schedule")?;
        let mut sched = Fields::new(&schedule_value, "schedule.")?;
        let schedule = match sched.text("kind")?.as_str() {
            "linear" => Schedule::Linear,
            "sigmoid" => Schedule::Sigmoid {
                start: sched.float("start")?,
                end: sched.float("end")?,
                tau: sched.float("tau")?,
            },
            other => return Err(bad("schedule.kind", format!("unknown schedule {other:?}"))),
        };
        sched.finish()?;
        let config = Config {
            preset: top.text("preset")?,
            channel_attention: top.flag("channel_attention")?,
            ffn: top.flag("ffn")?,
            smish: top.flag("smish")?,
            time_encoder: top.flag("time_encoder")?,
            agent_attention: top.flag("agent_attention")?,
            hide_free: top.flag("hide_free")?,
            update: match top.text("update")?.as_str() {
                "residual" => UpdateRule::Residual,
                "bridge" => UpdateRule::Bridge,
                other => return Err(bad("update", format!("unknown update rule {other:?}"))),
            },
            bridge: match top.text("bridge")?.as_str() {
                "linear" => BridgeForm::Linear,
                "square_root" => BridgeForm::SquareRoot,
                other => return Err(bad("bridge", format!("unknown bridge form {other:?}"))),
            },
            schedule,
            training: match top.text("training")?.as_str() {
                "teacher_forced" => TrainingMode::TeacherForced,
                "self_fed" => TrainingMode::SelfFed,
                other => return Err(bad("training", format!("unknown training mode {other:?}"))),
            },
            reproject: top.flag("reproject")?,
            train_iters: top.count("train_iters")?,
            infer_iters: top.count("infer_iters")?,
            max_disp: top.count("max_disp")?,
            widths: w,
            refinement: match top.map.contains_key("refinement") {
                true => top.count("refinement")?,
                false => 0,
            },
            refinement_radius: match top.map.contains_key("refinement_radius") {
                true => top.count("refinement_radius")?,
                false => DEFAULT_CANDIDATE_RADIUS,
            },
            refinement_passes: match top.map.contains_key("refinement_passes") {
                true => top.count("refinement_passes")?,
                false => DEFAULT_PASSES,
            },
        };
        top.finish()?;
        config.validate()?;
        Ok(config)
    }
}

/// The fields of one JSON object, taken one by one; `finish` reports any left over.
struct Fields<'a> {
    map: Map<String, Value>,
    prefix: &'a str,
}

impl<'a> Fields<'a> {
    fn new(value: &Value, prefix: &'a str) -> Result<Self, ConfigError> {
        match value {
            Value::Object(map) => Ok(Self {
                map: map.clone(),
                prefix,
            }),
            _ => Err(bad(prefix.trim_end_matches('.'), "must be a JSON object")),
        }
    }

    fn name(&self, key: &str) -> String {
        format!("{}{key}", self.prefix)
    }

    fn take(&mut self, key: &str) -> Result<Value, ConfigError> {
        self.map
            .remove(key)
            .ok_or_else(|| bad(&self.name(key), "missing"))
    }

    fn flag(&mut self, key: &str) -> Result<bool, ConfigError> {
        let name = self.name(key);
        self.take(key)?
            .as_bool()
            .ok_or_else(|| bad(&name, "must be true or false"))
    }

    fn text(&mut self, key: &str) -> Result<String, ConfigError> {
        let name = self.name(key);
        let v = self.take(key)?;
        v.as_str()
            .map(str::to_string)
            .ok_or_else(|| bad(&name, "must be a string"))
    }

    fn float(&mut self, key: &str) -> Result<f64, ConfigError> {
        let name = self.name(key);
        self.take(key)?
            .as_f64()
            .ok_or_else(|| bad(&name, "must be a number"))
    }

    fn count(&mut self, key: &str) -> Result<usize, ConfigError> {
        let name = self.name(key);
        self.take(key)?
            .as_u64()
            .map(|v| v as usize)
            .ok_or_else(|| bad(&name, "must be a non-negative integer"))
    }

    fn array<const N: usize>(&mut self, key: &str) -> Result<[usize; N], ConfigError> {
        let name = self.name(key);
        let problem = format!("must be an array of {N} non-negative integers");
        let value = self.take(key)?;
        let items = value.as_array().ok_or_else(|| bad(&name, &problem))?;
        let values: Option<Vec<usize>> = items
            .iter()
            .map(|v| v.as_u64().map(|u| u as usize))
            .collect();
        values
            .and_then(|v| v.try_into().ok())
            .ok_or_else(|| bad(&name, problem))
    }

    fn finish(self) -> Result<(), ConfigError> {
        match self.map.keys().next() {
            Some(key) => Err(bad(&self.name(key), "unknown field")),
            None => Ok(()),
        }
    }
}
