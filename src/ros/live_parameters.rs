//! The parameters that take effect while the node runs (`ros2 param set`, which also publishes
//! `/parameter_events`): `max_obs_age_ms` and the scheduler's blend (`scheduler.blend.mode` with its
//! `window_s`, `overlap_s` and `decay`). The control loop reads them every tick; a new blend applies from
//! the next chunk on. Every other parameter is read once at start-up, and setting one is refused with
//! the reason.

use super::parameter_bounds::bound;
use crate::control::scheduler::Blend;
use ros2_client::ParameterValue;

/// The blend parameters' values when the start-up blend does not use them (as the node's defaults).
const DEFAULT_WINDOW_S: f64 = 0.2;
const DEFAULT_OVERLAP_S: f64 = 0.4;
const DEFAULT_DECAY: f64 = 0.5;

#[derive(Debug, Clone, PartialEq)]
pub struct LiveParameters {
    pub max_obs_age_ms: f64,
    pub mode: String,
    pub window_s: f64,
    pub overlap_s: f64,
    pub decay: f64,
    /// False for a baseline checkpoint: only a diffusion policy can inpaint.
    pub inpaint_allowed: bool,
    /// Counts applied changes, so the control loop notices one.
    pub version: u64,
}

impl LiveParameters {
    pub fn new(max_obs_age_ms: f64, blend: Blend, inpaint_allowed: bool) -> Self {
        let mut p = Self {
            max_obs_age_ms,
            mode: String::new(),
            window_s: DEFAULT_WINDOW_S,
            overlap_s: DEFAULT_OVERLAP_S,
            decay: DEFAULT_DECAY,
            inpaint_allowed,
            version: 0,
        };
        match blend {
            Blend::None => p.mode = "none".into(),
            Blend::Linear { window_s } => (p.mode, p.window_s) = ("linear".into(), window_s),
            Blend::Ensemble { decay } => (p.mode, p.decay) = ("ensemble".into(), decay),
            Blend::Inpaint { overlap_s } => (p.mode, p.overlap_s) = ("inpaint".into(), overlap_s),
        }
        p
    }

    pub fn blend(&self) -> Blend {
        match self.mode.as_str() {
            "linear" => Blend::Linear { window_s: self.window_s },
            "ensemble" => Blend::Ensemble { decay: self.decay },
            "inpaint" => Blend::Inpaint { overlap_s: self.overlap_s },
            _ => Blend::None,
        }
    }

    /// The dynamic parameters as (name, value), all four blend fields included, to declare on the node.
    pub fn declared(&self) -> Vec<(&'static str, ParameterValue)> {
        vec![
            ("max_obs_age_ms", ParameterValue::Double(self.max_obs_age_ms)),
            ("scheduler.blend.mode", ParameterValue::String(self.mode.clone())),
            ("scheduler.blend.window_s", ParameterValue::Double(self.window_s)),
            ("scheduler.blend.overlap_s", ParameterValue::Double(self.overlap_s)),
            ("scheduler.blend.decay", ParameterValue::Double(self.decay)),
        ]
    }

    /// The blend parameters' descriptions (`ros2 param describe`); max_obs_age_ms is described by its
    /// config field (ros/config.rs).
    pub const DOCS: &'static [(&'static str, &'static str)] = &[
        ("scheduler.blend.mode", "How the stream passes from one chunk to the next: none (switch at once), linear (cross-fade over window_s), ensemble (ACT temporal ensembling with decay) or inpaint (real-time chunking: each chunk is sampled to continue the executing one, guided over overlap_s). A change applies from the next chunk on."),
        ("scheduler.blend.window_s", "linear: the cross-fade's length, s."),
        ("scheduler.blend.overlap_s", "inpaint: how long after its frozen steps a new chunk is guided toward the executing one, s."),
        ("scheduler.blend.decay", "ensemble: each recent chunk's plan is weighted exp(-decay * i), i = 0 the oldest."),
    ];

    /// Why every other parameter refuses a change (set and describe say it the same way).
    pub const READ_ONLY: &'static str =
        "read-only: playfusion reads it at start-up; set it in a params file or with -p and restart the node";

    pub fn is_dynamic(name: &str) -> bool {
        name == "max_obs_age_ms" || Self::DOCS.iter().any(|(n, _)| *n == name)
    }

    /// Why `name := value` cannot be applied, or Ok.
    pub fn check(&self, name: &str, value: &ParameterValue) -> Result<(), String> {
        match name {
            "max_obs_age_ms" | "scheduler.blend.window_s" | "scheduler.blend.overlap_s" | "scheduler.blend.decay" => {
                let b = bound(name).expect("every live number has a range in parameter_descriptors.rs");
                match number(value) {
                    Some(v) if b.admits(v) => Ok(()),
                    Some(_) => Err(format!("{name} {}", b.allowed)),
                    None => Err(format!("{name} takes a number ({})", b.allowed)),
                }
            }
            "scheduler.blend.mode" => match value {
                ParameterValue::String(m) if m == "inpaint" && !self.inpaint_allowed => {
                    Err("scheduler.blend.mode inpaint needs a diffusion policy; this checkpoint is a baseline (GCBC, C-BeT or Play-LMP)"
                        .into())
                }
                ParameterValue::String(m) if ["none", "linear", "ensemble", "inpaint"].contains(&m.as_str()) => Ok(()),
                _ => Err("scheduler.blend.mode must be none, linear, ensemble or inpaint".into()),
            },
            _ => Err(format!("parameter '{name}' is {}", Self::READ_ONLY)),
        }
    }

    /// Applies a checked value.
    pub fn apply(&mut self, name: &str, value: &ParameterValue) {
        let number = number(value).unwrap_or(f64::NAN);
        match (name, value) {
            ("max_obs_age_ms", _) => self.max_obs_age_ms = number,
            ("scheduler.blend.window_s", _) => self.window_s = number,
            ("scheduler.blend.overlap_s", _) => self.overlap_s = number,
            ("scheduler.blend.decay", _) => self.decay = number,
            ("scheduler.blend.mode", ParameterValue::String(m)) => self.mode = m.clone(),
            _ => return,
        }
        self.version += 1;
    }
}

fn number(value: &ParameterValue) -> Option<f64> {
    match value {
        ParameterValue::Double(v) => Some(*v),
        ParameterValue::Integer(v) => Some(*v as f64),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blend_and_watchdog_change_and_everything_else_is_refused_with_a_reason() {
        let mut p = LiveParameters::new(500.0, Blend::Inpaint { overlap_s: 0.4 }, true);
        assert_eq!(p.blend(), Blend::Inpaint { overlap_s: 0.4 });
        assert_eq!(p.declared().len(), 5);
        for (name, value) in [
            ("scheduler.blend.mode", ParameterValue::String("linear".into())),
            ("scheduler.blend.window_s", ParameterValue::Double(0.1)),
            ("max_obs_age_ms", ParameterValue::Integer(50)),
        ] {
            p.check(name, &value).unwrap();
            p.apply(name, &value);
        }
        assert_eq!((p.blend(), p.max_obs_age_ms, p.version), (Blend::Linear { window_s: 0.1 }, 50.0, 3));
        assert!(p.check("max_obs_age_ms", &ParameterValue::Double(0.0)).unwrap_err().contains("1..=60000"));
        assert!(p.check("max_obs_age_ms", &ParameterValue::String("x".into())).unwrap_err().contains("number"));
        assert!(p.check("scheduler.blend.mode", &ParameterValue::String("fade".into())).unwrap_err().contains("none, linear"));
        assert!(p.check("control_rate_hz", &ParameterValue::Double(50.0)).unwrap_err().contains("read-only"));
        let gcbc = LiveParameters::new(500.0, Blend::Linear { window_s: 0.2 }, false);
        assert!(gcbc.check("scheduler.blend.mode", &ParameterValue::String("inpaint".into())).unwrap_err().contains("GCBC"));
        assert!(LiveParameters::is_dynamic("scheduler.blend.decay") && !LiveParameters::is_dynamic("control_rate_hz"));
    }
}
