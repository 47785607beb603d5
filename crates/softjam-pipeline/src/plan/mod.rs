//! Pipeline file → validated plan with cache keys.

use serde::{Deserialize, Serialize};
use softjam_sim::RunConfig;
use std::collections::BTreeMap;

pub const PIPELINE_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("pipeline file is not valid TOML or has an unknown key: {0}")]
    Toml(String),
    #[error("invalid `{field}` = {value}: {allowed}")]
    Invalid {
        field: String,
        value: String,
        allowed: String,
    },
    #[error("run {key} ({what}): {source}")]
    Run {
        key: String,
        what: String,
        source: softjam_sim::ConfigError,
    },
}

fn invalid(
    field: impl Into<String>,
    value: impl std::fmt::Display,
    allowed: impl Into<String>,
) -> PipelineError {
    PipelineError::Invalid {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// Lists of values to sweep over; the runs are their Cartesian product.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sweep {
    pub phi: Vec<f64>,
    pub dim: Vec<u32>,
    pub n: Vec<u64>,
    pub seed: Vec<u64>,
    pub a: Vec<f64>,
    /// Integrator settings to compare (`[[sweep.variant]]`), outermost in the product.
    pub variant: Vec<Variant>,
}

/// One integrator setting of a sweep: the run keys it sets, under a label of its own
/// (`variant=<label>` in the run labels).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub label: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<softjam_sim::IntegratorKind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tol: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub norm: Option<softjam_sim::ErrorNorm>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drag: Option<softjam_sim::DragKind>,
    /// The DPD drag's background drag `dpd.zeta0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub zeta0: Option<f64>,
}

impl Variant {
    fn apply(&self, c: &mut RunConfig) {
        if let Some(i) = self.integrator {
            c.integrator = i;
        }
        if let Some(a) = self.a {
            c.a = a;
        }
        if let Some(t) = self.tol {
            c.rkc.tol = Some(t);
        }
        if let Some(n) = self.norm {
            c.rkc.norm = n;
        }
        if let Some(t) = self.temperature {
            c.temperature = t;
        }
        if let Some(dt) = self.dt {
            c.dt = Some(dt);
        }
        if let Some(d) = self.drag {
            c.drag = d;
        }
        if let Some(z) = self.zeta0 {
            c.dpd.zeta0 = z;
        }
    }
}

pub const ANALYSES: [&str; 7] = softjam_analysis::analyze::NAMES;
/// Every figure kind with the analysis whose tables it reads: one list, so a kind cannot be
/// accepted here and drawn from the wrong tables.
pub const FIGURE_SOURCES: [(&str, &str); 10] = [
    ("decay", "decay"),
    ("ensemble_decay", "decay"),
    ("ensemble_l_star", "correlate"),
    ("speeds", "speeds"),
    ("maps", "fields"),
    ("arrows", "displacements"),
    ("correlation", "correlate"),
    ("l_star", "correlate"),
    ("msd", "msd"),
    ("intermittency", "intermittency"),
];
pub const FIGURES: [&str; 10] = {
    let mut k = [""; 10];
    let mut i = 0;
    while i < 10 {
        k[i] = FIGURE_SOURCES[i].0;
        i += 1;
    }
    k
};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisSpec {
    /// A `softjam-analyze` subcommand.
    pub kind: String,
    /// Its flags, e.g. `["--fit-min", "10"]`.
    #[serde(default)]
    pub args: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FigureSpec {
    /// File name (without extension) of the figure.
    pub name: String,
    /// What it plots (README, "Figures"): `decay` and `l_star` (one curve per run), `speeds`,
    /// `maps`, `arrows`, `correlation`, `msd`, `intermittency` (one run).
    pub kind: String,
    /// The run label (e.g. `phi=0.9`) of a one-run figure; default the first run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run: Option<String>,
    /// The frame time of `maps` (default the last one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// The side of the square window that `maps` and `arrows` show (default min(L, 120) for `maps`, min(L, 80) for `arrows`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<f64>,
    /// The χ field of `correlation`: `chi_v`, `chi_D2` (default) or `chi_abs_dV_dt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantity: Option<String>,
}

impl FigureSpec {
    /// Figures of every run of the plan (the rest show one run).
    pub fn all_runs(&self) -> bool {
        matches!(
            self.kind.as_str(),
            "decay" | "l_star" | "ensemble_decay" | "ensemble_l_star"
        )
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    pub version: u32,
    pub name: String,
    /// The base run configuration (the keys of a run file).
    pub run: RunConfig,
    #[serde(default)]
    pub sweep: Sweep,
    #[serde(default)]
    pub analysis: Vec<AnalysisSpec>,
    #[serde(default)]
    pub figure: Vec<FigureSpec>,
    /// How the ensemble table compares groups of seeds (`[ensemble]`).
    #[serde(default)]
    pub ensemble: EnsembleSpec,
}

/// `[ensemble]`: the time at which the ensemble table reads speeds and the MSD, and the group
/// the others are compared with (a run label without its `seed=` part, e.g.
/// `variant=euler-a0.005`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnsembleSpec {
    pub t_ref: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
}

impl Default for EnsembleSpec {
    fn default() -> Self {
        Self {
            t_ref: 1000.0,
            reference: None,
        }
    }
}

/// One thing the pipeline makes, with the key that decides whether it must be remade.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Artefact {
    pub kind: String,
    pub name: String,
    pub key: String,
    pub inputs: Vec<String>,
}

#[derive(Clone, Debug)]
pub struct RunItem {
    pub key: String,
    pub label: String,
    pub config: RunConfig,
}

#[derive(Clone, Debug)]
pub struct AnalysisItem {
    pub key: String,
    pub run_key: String,
    pub spec: AnalysisSpec,
}

#[derive(Clone, Debug)]
pub struct FigureItem {
    pub key: String,
    pub spec: FigureSpec,
    /// (run label, analysis key) of every table it reads.
    pub inputs: Vec<(String, String)>,
}

#[derive(Clone, Debug)]
pub struct Plan {
    pub name: String,
    pub ensemble: EnsembleSpec,
    pub runs: Vec<RunItem>,
    pub analyses: Vec<AnalysisItem>,
    pub figures: Vec<FigureItem>,
}

fn hash(parts: &[&str]) -> String {
    let mut h = blake3::Hasher::new();
    for p in parts {
        h.update(p.as_bytes());
        h.update(&[0]);
    }
    h.finalize().to_hex()[..16].to_string()
}

/// The analysis a figure reads (`None` for a kind that is not one).
fn figure_source(kind: &str) -> Option<&'static str> {
    FIGURE_SOURCES
        .iter()
        .find(|(k, _)| *k == kind)
        .map(|(_, source)| *source)
}

impl Pipeline {
    pub fn from_toml(text: &str) -> Result<Self, PipelineError> {
        toml::from_str(text).map_err(|e| PipelineError::Toml(e.to_string()))
    }

    /// The pipeline with `key.path=value` overrides applied to the file's TOML before it is
    /// read (`run.n=65536`, `sweep.phi=[0.9]`, `name="quick"`); the value is TOML, or a bare
    /// string. Overridden runs get their own keys, so they never mix with the full ones.
    pub fn from_toml_with(text: &str, sets: &[String]) -> Result<Self, PipelineError> {
        let mut doc: toml::Table =
            toml::from_str(text).map_err(|e| PipelineError::Toml(e.to_string()))?;
        for s in sets {
            let (path, value) = s
                .split_once('=')
                .ok_or_else(|| invalid("--set", s, "key.path=value"))?;
            let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(value.to_string()));
            let keys: Vec<&str> = path.trim().split('.').collect();
            let (last, parents) = keys
                .split_last()
                .ok_or_else(|| invalid("--set", s, "key.path=value"))?;
            let mut t = &mut doc;
            for k in parents {
                t = t
                    .entry(k.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                    .as_table_mut()
                    .ok_or_else(|| invalid("--set", s, format!("{k} is not a table")))?;
            }
            t.insert(last.to_string(), value);
        }
        doc.try_into()
            .map_err(|e: toml::de::Error| PipelineError::Toml(e.to_string()))
    }

    pub fn plan(&self) -> Result<Plan, PipelineError> {
        if self.version != PIPELINE_VERSION {
            return Err(invalid(
                "version",
                self.version,
                format!("this softjam reads pipeline version {PIPELINE_VERSION}"),
            ));
        }
        let mut configs = vec![(String::new(), self.run.clone())];
        if !self.sweep.variant.is_empty() {
            let mut seen = std::collections::BTreeSet::new();
            for v in &self.sweep.variant {
                if v.label.is_empty() || v.label.contains([',', '=']) || !seen.insert(&v.label) {
                    return Err(invalid(
                        "sweep.variant.label",
                        &v.label,
                        "a non-empty label without `,` or `=`, different for each variant",
                    ));
                }
            }
            configs = self
                .sweep
                .variant
                .iter()
                .map(|v| {
                    let mut c = self.run.clone();
                    v.apply(&mut c);
                    (format!("variant={}", v.label), c)
                })
                .collect();
        }
        macro_rules! expand {
            ($field:ident) => {
                if !self.sweep.$field.is_empty() {
                    configs = configs
                        .into_iter()
                        .flat_map(|(label, c)| {
                            self.sweep.$field.iter().map(move |v| {
                                let mut c = c.clone();
                                c.$field = v.clone();
                                (
                                    format!(
                                        "{label}{}{}={}",
                                        if label.is_empty() { "" } else { "," },
                                        stringify!($field),
                                        v
                                    ),
                                    c,
                                )
                            })
                        })
                        .collect();
                }
            };
        }
        expand!(dim);
        expand!(n);
        expand!(phi);
        expand!(a);
        expand!(seed);
        let mut runs = Vec::new();
        for (label, c) in configs {
            let toml = c.to_toml().map_err(|source| PipelineError::Run {
                key: "(none)".into(),
                what: if label.is_empty() {
                    "base".into()
                } else {
                    label.clone()
                },
                source,
            })?;
            let format = softjam_schema::FORMAT_VERSION.to_string();
            let mut parts = vec!["run", toml.as_str(), format.as_str()];
            parts.extend(softjam_sim::numerics_revision(c.integrator));
            let key = hash(&parts);
            let label = if label.is_empty() {
                "base".to_string()
            } else {
                label
            };
            c.clone().validate().map_err(|source| PipelineError::Run {
                key: key.clone(),
                what: label.clone(),
                source,
            })?;
            runs.push(RunItem {
                key,
                label,
                config: c,
            });
        }
        let mut analyses = Vec::new();
        for a in &self.analysis {
            if !ANALYSES.contains(&a.kind.as_str()) {
                return Err(invalid(
                    "analysis.kind",
                    &a.kind,
                    format!("one of {ANALYSES:?}"),
                ));
            }
            for r in &runs {
                let args = a.args.join("\u{1f}");
                let mut parts = vec!["analysis", &r.key, &a.kind, &args];
                parts.extend(softjam_analysis::revision(&a.kind));
                let key = hash(&parts);
                analyses.push(AnalysisItem {
                    key,
                    run_key: r.key.clone(),
                    spec: a.clone(),
                });
            }
        }
        let mut figures = Vec::new();
        for f in &self.figure {
            let src = figure_source(&f.kind)
                .ok_or_else(|| invalid("figure.kind", &f.kind, format!("one of {FIGURES:?}")))?;
            let chosen: Vec<&RunItem> = if f.all_runs() {
                runs.iter().collect()
            } else {
                match &f.run {
                    Some(l) => vec![runs.iter().find(|r| &r.label == l).ok_or_else(|| {
                        let labels: Vec<&str> = runs.iter().map(|r| r.label.as_str()).collect();
                        invalid("figure.run", l, format!("one of the run labels {labels:?}"))
                    })?],
                    None => runs.iter().take(1).collect(),
                }
            };
            if let Some(q) = &f.quantity {
                const Q: [&str; 3] = ["chi_v", "chi_D2", "chi_abs_dV_dt"];
                if !Q.contains(&q.as_str()) {
                    return Err(invalid("figure.quantity", q, format!("one of {Q:?}")));
                }
            }
            if let Some(w) = f.window {
                if !(w > 0.0 && w.is_finite()) {
                    return Err(invalid("figure.window", w, "a positive side length"));
                }
            }
            let mut inputs = Vec::new();
            for r in chosen {
                let a = analyses
                    .iter()
                    .find(|a| a.run_key == r.key && a.spec.kind == src)
                    .ok_or_else(|| {
                        invalid(
                            "figure.kind",
                            &f.kind,
                            format!("needs an analysis of kind `{src}` in the pipeline"),
                        )
                    })?;
                inputs.push((r.label.clone(), a.key.clone()));
            }
            let ins: Vec<&str> = inputs.iter().map(|i| i.1.as_str()).collect();
            // Every option of the figure decides its key, so editing one re-plots it.
            let spec = toml::to_string(f).map_err(|e| PipelineError::Toml(e.to_string()))?;
            let key = hash(&[&["figure", &spec], ins.as_slice()].concat());
            figures.push(FigureItem {
                key,
                spec: f.clone(),
                inputs,
            });
        }
        if let Some(r) = &self.ensemble.reference {
            let groups: Vec<String> = runs.iter().map(|x| group_of(&x.label)).collect();
            if !groups.contains(r) {
                return Err(invalid(
                    "ensemble.reference",
                    r,
                    format!("one of the groups {groups:?}"),
                ));
            }
        }
        Ok(Plan {
            ensemble: self.ensemble.clone(),
            name: self.name.clone(),
            runs,
            analyses,
            figures,
        })
    }
}

impl Plan {
    /// Every artefact with its key and inputs, for the manifest and `--dry-run`.
    pub fn artefacts(&self) -> Vec<Artefact> {
        let mut v: Vec<Artefact> = self
            .runs
            .iter()
            .map(|r| Artefact {
                kind: "run".into(),
                name: r.label.clone(),
                key: r.key.clone(),
                inputs: vec![],
            })
            .collect();
        v.extend(self.analyses.iter().map(|a| Artefact {
            kind: format!("analysis:{}", a.spec.kind),
            name: a.spec.kind.clone(),
            key: a.key.clone(),
            inputs: vec![a.run_key.clone()],
        }));
        v.extend(self.figures.iter().map(|f| Artefact {
            kind: format!("figure:{}", f.spec.kind),
            name: f.spec.name.clone(),
            key: f.key.clone(),
            inputs: f.inputs.iter().map(|i| i.1.clone()).collect(),
        }));
        v
    }

    pub fn labels(&self) -> BTreeMap<String, String> {
        self.runs
            .iter()
            .map(|r| (r.key.clone(), r.label.clone()))
            .collect()
    }
}

/// The run label without its `seed=…` part: the runs of one group differ only in the seed.
pub fn group_of(label: &str) -> String {
    let parts: Vec<&str> = label
        .split(',')
        .filter(|p| !p.starts_with("seed="))
        .collect();
    if parts.is_empty() {
        "all".to_string()
    } else {
        parts.join(",")
    }
}

#[cfg(test)]
mod tests;
