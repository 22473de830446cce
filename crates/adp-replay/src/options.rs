//! How to replay: [`ReplayOptions`], a plain struct whose every field has a default
//! (`ReplayOptions::default()` is the `official` preset, the log's own topics, the audit
//! on, the FLOPs estimate on OpenVLA-OFT 7B at ρ = 0.75), and [`GateChoice`], where its
//! gate comes from. A config's notes (keys read without effect, or read in a way a user
//! may not expect) come back as data ([`Configured::notes`]) for the front end to show:
//! `adp-cli` prints them, the wheel raises them as `adp.ConfigWarning`.
//!
//! ```
//! use adp_replay::{GateChoice, ReplayOptions};
//!
//! let configured = ReplayOptions::configure(GateChoice::Preset("paper".into()))?;
//! assert!(configured.notes.is_empty());
//! let mut options = configured.options;
//! options.add_field("pose=pose.position")?;
//! options.check()?;
//! assert_eq!(options.gate_label, "paper preset");
//! assert_eq!(options.read.pose_field.as_deref(), Some("pose.position"));
//! # Ok::<(), adp_replay::ReplayError>(())
//! ```

use std::path::PathBuf;

use adp_core::Config;
use adp_core::config::{GateConfig, Note, Source as MotionSource};
use adp_log::ReadOptions;

use crate::audit::Tolerance;
use crate::cost::{self, Estimate};
use crate::episode::EpisodeReport;
use crate::error::{ReplayError, Result};
use crate::report::FileReport;

/// The model of the FLOPs estimate when none is named.
pub const DEFAULT_MODEL: &str = "openvla-oft-7b";

/// Where a replay's gate comes from.
#[derive(Debug, Clone)]
pub enum GateChoice {
    /// A named preset (`official`, `official-avg`, `paper`).
    Preset(String),
    /// A config file: the project's TOML or JSON, or the reference implementation's JSON.
    File(PathBuf),
    /// A config read already, and how to name it in reports.
    Given {
        /// The config.
        config: Config,
        /// Its name (`config (dict)`).
        label: String,
    },
}

/// The FLOPs estimate's settings (SPEC §7).
#[derive(Debug, Clone, PartialEq)]
pub struct CostSettings {
    /// The cost model's preset.
    pub model: String,
    /// Keep ratio ρ of pruned windows.
    pub ratio: f64,
}

impl Default for CostSettings {
    fn default() -> Self {
        CostSettings {
            model: DEFAULT_MODEL.into(),
            ratio: adp_core::config::SelectorSettings::default().ratio,
        }
    }
}

/// How to replay: the gate, the source of motion, the topics, the audit, the estimate.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The gate's configuration.
    pub gate: GateConfig,
    /// How the configuration is named in reports (`official preset`, `config gate.toml`).
    pub gate_label: String,
    /// The source of motion the caller insists on, if any (else the gate's own when the
    /// log has it, the other otherwise).
    pub mode: Option<MotionSource>,
    /// ω for logs with poses but no chunks (else the log's `omega` metadata).
    pub omega: Option<usize>,
    /// Topics and fields.
    pub read: ReadOptions,
    /// Whether to audit logged decisions.
    pub audit: bool,
    /// δ tolerance of the audit.
    pub tolerance: Tolerance,
    /// Stop (an error) at the first message of a used channel that cannot be decoded.
    pub strict: bool,
    /// The FLOPs estimate.
    pub cost: CostSettings,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            gate: GateConfig::default(),
            gate_label: "official preset".into(),
            mode: None,
            omega: None,
            read: ReadOptions::default(),
            audit: true,
            tolerance: Tolerance::default(),
            strict: false,
            cost: CostSettings::default(),
        }
    }
}

/// Options made from a config, and what the config's reading noted.
#[derive(Debug, Clone)]
pub struct Configured {
    /// The options: the config's gate, its selector's ρ for the estimate, the defaults of
    /// everything else.
    pub options: ReplayOptions,
    /// Keys accepted without effect or read specially, for the caller to show.
    pub notes: Vec<Note>,
}

impl ReplayOptions {
    /// The options of a named preset, with the defaults of everything else.
    ///
    /// # Errors
    /// [`ReplayError::Core`] for an unknown preset.
    pub fn preset(name: &str) -> Result<Self> {
        Ok(ReplayOptions {
            gate: GateConfig::preset(name)?,
            gate_label: format!("{name} preset"),
            ..ReplayOptions::default()
        })
    }

    /// The options of a gate config (a preset, a file, a config read already): its gate,
    /// its selector's keep ratio for the estimate, the defaults of everything else, and
    /// the notes of its reading.
    ///
    /// # Errors
    /// [`ReplayError::Core`] for an unknown preset or a bad config file.
    pub fn configure(choice: GateChoice) -> Result<Configured> {
        let (config, gate_label) = match choice {
            GateChoice::Preset(name) => (
                Config {
                    gate: GateConfig::preset(&name)?,
                    ..Config::default()
                },
                format!("{name} preset"),
            ),
            GateChoice::File(path) => (
                Config::from_path(&path)?,
                format!("config {}", path.display()),
            ),
            GateChoice::Given { config, label } => (config, label),
        };
        let Config {
            gate,
            selector,
            notes,
        } = config;
        Ok(Configured {
            options: ReplayOptions {
                gate,
                gate_label,
                cost: CostSettings {
                    ratio: selector.ratio,
                    ..CostSettings::default()
                },
                ..ReplayOptions::default()
            },
            notes,
        })
    }

    /// Reads a field path as `ROLE=PATH` with `ROLE` `actions` or `pose`
    /// (`actions=data`, `pose=pose.position`), as `--field` gives it ([`add_field`]).
    ///
    /// # Errors
    /// As [`add_field`].
    pub fn add_field(&mut self, spec: &str) -> Result<()> {
        add_field(&mut self.read, spec)
    }

    /// Checks what the types do not, before any file is read: the estimate's model and
    /// ρ, the audit's tolerance.
    ///
    /// # Errors
    /// [`ReplayError::Setting`] or [`ReplayError::Core`] naming the bad setting.
    pub fn check(&self) -> Result<()> {
        cost::check(&self.cost.model, self.cost.ratio)?;
        let rel = self.tolerance.rel;
        if !(rel.is_finite() && rel >= 0.0) {
            return Err(ReplayError::Setting(format!(
                "--tolerance must be a non-negative number, got {rel}"
            )));
        }
        Ok(())
    }

    /// The FLOPs estimate at pruned share `gamma` (`None` for a model the checks refuse).
    pub fn estimate(&self, gamma: f64) -> Option<Estimate> {
        cost::estimate(&self.cost.model, self.cost.ratio, gamma).ok()
    }

    /// The episode report of a replayed file, with the estimate at its γ.
    pub fn report(&self, label: &str, report: &FileReport) -> EpisodeReport {
        let estimate = report.tally.pruned_share().and_then(|g| self.estimate(g));
        EpisodeReport::of(label, report, estimate.as_ref())
    }
}

/// Reads a field path as `ROLE=PATH` into `read`: `ROLE` is `actions` (also `action`,
/// `chunks`) or `pose` (`poses`), `PATH` a field path (`data`, `pose.position`).
///
/// # Errors
/// [`ReplayError::Setting`] without `=` or for an unknown role, [`ReplayError::Log`]
/// for a malformed path.
pub fn add_field(read: &mut ReadOptions, spec: &str) -> Result<()> {
    let Some((role, path)) = spec.split_once('=') else {
        return Err(ReplayError::Setting(format!(
            "--field {spec:?}: expected ROLE=PATH with ROLE actions or pose (e.g. actions=data)"
        )));
    };
    let path = path.trim();
    adp_log::path::FieldPath::parse(path)?;
    match role.trim() {
        "actions" | "action" | "chunks" => read.actions_field = Some(path.to_string()),
        "pose" | "poses" => read.pose_field = Some(path.to_string()),
        other => {
            return Err(ReplayError::Setting(format!(
                "--field {spec:?}: unknown role {other:?} (expected actions or pose)"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_by_role() {
        let mut o = ReplayOptions::default();
        o.add_field("actions=data").unwrap();
        o.add_field(" pose = pose.position").unwrap();
        assert_eq!(o.read.actions_field.as_deref(), Some("data"));
        assert_eq!(o.read.pose_field.as_deref(), Some("pose.position"));
        for bad in ["data", "velocity=x", "pose=a[b"] {
            assert!(ReplayOptions::default().add_field(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn checks_before_reading() {
        let mut o = ReplayOptions::default();
        assert!(o.check().is_ok());
        o.tolerance.rel = f64::NAN;
        assert!(o.check().unwrap_err().to_string().contains("--tolerance"));
        let mut o = ReplayOptions::default();
        o.cost.ratio = 1.5;
        assert!(o.check().is_err());
        o.cost = CostSettings {
            model: "gpt".into(),
            ratio: 0.5,
        };
        assert!(o.check().unwrap_err().to_string().contains("unknown model"));
    }

    #[test]
    fn a_config_brings_its_notes_and_its_ratio() {
        let config = Config::from_json_str(
            r#"{"decision_method": "adjacent", "L_eff": 0.1, "qk_keep_ratio": 0.5}"#,
        )
        .unwrap();
        let c = ReplayOptions::configure(GateChoice::Given {
            config,
            label: "config (dict)".into(),
        })
        .unwrap();
        assert_eq!(c.notes.len(), 1);
        assert_eq!(c.notes[0].key, "L_eff");
        assert_eq!(c.options.cost.ratio, 0.5);
        assert_eq!(c.options.gate_label, "config (dict)");
        assert!(
            ReplayOptions::configure(GateChoice::Preset("fast".into()))
                .unwrap_err()
                .is_config()
        );
    }
}
