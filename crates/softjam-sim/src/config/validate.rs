//! Checking a configuration and resolving it into a [`Plan`].

use super::*;

impl RunConfig {
    fn drag_params(&self) -> Result<Option<crate::dpd::Params>, ConfigError> {
        if self.drag == DragKind::Solvent {
            if !self.dpd.is_default() {
                return Err(invalid(
                    "dpd",
                    "(set)",
                    "`[dpd]` applies to drag = \"dpd\" only: set drag = \"dpd\" or remove the table",
                ));
            }
            return Ok(None);
        }
        let d = &self.dpd;
        if !(d.zeta > 0.0 && d.zeta.is_finite()) {
            return Err(invalid("dpd.zeta", d.zeta, "must be positive and finite"));
        }
        if !(d.zeta0 >= 0.0 && d.zeta0.is_finite()) {
            return Err(invalid("dpd.zeta0", d.zeta0, "must be ≥ 0 and finite"));
        }
        if d.weight == crate::dpd::Weight::GrootWarren && d.zeta0 == 0.0 {
            return Err(invalid(
                "dpd.zeta0",
                d.zeta0,
                "weight = \"groot-warren\" needs zeta0 > 0: its drag vanishes faster than the force as a contact opens, so without a background drag the velocity diverges",
            ));
        }
        if !(d.range >= 0.0 && d.range < self.skin) {
            return Err(invalid(
                "dpd.range",
                d.range,
                format!("must be in [0, skin = {}): the neighbour list holds the pairs within R_i + R_j + range only while particles move less than skin − range between builds", self.skin),
            ));
        }
        if !(d.tolerance > 0.0 && d.tolerance < 1.0) {
            return Err(invalid("dpd.tolerance", d.tolerance, "must be in (0, 1)"));
        }
        if d.max_iterations == 0 {
            return Err(invalid("dpd.max_iterations", 0, "must be at least 1"));
        }
        if self.temperature > 0.0 {
            return Err(invalid(
                "temperature",
                self.temperature,
                "thermal noise is implemented for the solvent drag only (with drag = \"dpd\" it would have to be correlated between particles)",
            ));
        }
        if self.integrator == IntegratorKind::Rkc && d.weight == crate::dpd::Weight::GrootWarren {
            return Err(invalid(
                "dpd.weight",
                "groot-warren",
                "the stabilized integrator needs weight = \"contact\" with drag = \"dpd\": its stage count uses the bound ρ ≤ 2/(ζ D_min²), which a weight vanishing at contact does not have",
            ));
        }
        Ok(Some(d.params()))
    }

    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Toml(e.to_string()))
    }

    /// The configuration as TOML; an error for what TOML cannot hold (an init path that is
    /// not UTF-8).
    pub fn to_toml(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Unwritable(e.to_string()))
    }

    /// Checks every field and resolves the plan.
    pub fn validate(self) -> Result<Plan, ConfigError> {
        if self.version != CONFIG_VERSION {
            return Err(invalid(
                "version",
                self.version,
                format!("this softjam reads version {CONFIG_VERSION}"),
            ));
        }
        let dim = match self.dim {
            2 | 3 => self.dim as usize,
            d => return Err(invalid("dim", d, "must be 2 or 3")),
        };
        let file_init = self.init.kind == InitKind::File;
        if !file_init && (self.n < 2 || self.n % 2 != 0 || self.n > u32::MAX as u64) {
            return Err(invalid(
                "n",
                self.n,
                "must be even and in [2, 4294967294]: N/2 small and N/2 large particles",
            ));
        }
        let phi_given = !(file_init && self.init.box_side.is_some());
        if phi_given && !(self.phi > 0.0 && self.phi <= 2.0) {
            return Err(invalid("phi", self.phi, "must be in (0, 2]"));
        }
        let time_step = match self.dt {
            Some(dt) if !(dt > 0.0 && dt.is_finite()) => {
                return Err(invalid(
                    "dt",
                    dt,
                    "a fixed step must be positive and finite",
                ))
            }
            Some(dt) => TimeStep::Fixed(dt),
            None => {
                if !(self.a > 0.0 && self.a.is_finite()) {
                    return Err(invalid(
                        "a",
                        self.a,
                        "must be positive and finite (Δt = a / v_max)",
                    ));
                }
                let cap = match self.dt_max {
                    Cap::Value(c) if c > 0.0 && c.is_finite() => Some(c),
                    Cap::Value(c) => {
                        return Err(invalid(
                            "dt_max",
                            c,
                            "must be positive and finite, or `none`",
                        ))
                    }
                    Cap::Word(CapWord::None) => None,
                };
                TimeStep::Adaptive { a: self.a, cap }
            }
        };
        let k = &self.rkc;
        let tol = k.tol_for(self.dim);
        if !(tol > 0.0 && tol <= 1.0) {
            return Err(invalid("rkc.tol", tol, "must be in (0, 1] (units of R_s)"));
        }
        if !(2..=100_000).contains(&k.max_stages) {
            return Err(invalid(
                "rkc.max_stages",
                k.max_stages,
                "must be in [2, 100000]",
            ));
        }
        if !(k.h0 > 0.0 && k.h0.is_finite()) {
            return Err(invalid("rkc.h0", k.h0, "must be positive and finite"));
        }
        if !(self.temperature >= 0.0 && self.temperature.is_finite()) {
            return Err(invalid(
                "temperature",
                self.temperature,
                "must be ≥ 0 and finite",
            ));
        }
        if self.temperature > 0.0 {
            if self.integrator == IntegratorKind::Rkc {
                return Err(invalid(
                    "temperature",
                    self.temperature,
                    "the stabilized integrator has no stochastic variant: use integrator = \"euler\" with a fixed `dt` for T > 0",
                ));
            }
            if self.dt.is_none() {
                return Err(invalid(
                    "temperature",
                    self.temperature,
                    "T > 0 needs a fixed `dt`: with noise v_max is set by the noise, so the adaptive rule Δt = a / v_max is meaningless",
                ));
            }
        }
        let rkc = match self.integrator {
            IntegratorKind::Euler => None,
            IntegratorKind::Rkc => {
                if let Some(dt) = self.dt {
                    return Err(invalid(
                        "dt",
                        dt,
                        "integrator = \"rkc\" chooses its own steps: leave `dt` out, or use euler",
                    ));
                }
                Some(Rkc {
                    tol,
                    norm: k.norm,
                    max_stages: k.max_stages,
                    h0: k.h0,
                })
            }
        };
        if !(self.t_end > 0.0 && self.t_end.is_finite()) {
            return Err(invalid("t_end", self.t_end, "must be positive and finite"));
        }
        if self.steps == Some(0) {
            return Err(invalid("steps", 0, "must be at least 1 (or left out)"));
        }
        if !(self.skin > 0.0 && self.skin.is_finite()) {
            return Err(invalid("skin", self.skin, "must be positive and finite"));
        }
        let i = &self.init;
        if i.kind == InitKind::ThermalSwell {
            if !(i.phi0 > 0.0 && i.phi0 <= self.phi) {
                return Err(invalid(
                    "init.phi0",
                    i.phi0,
                    format!("must be in (0, phi = {}]", self.phi),
                ));
            }
            if !(i.temperature >= 0.0 && i.temperature.is_finite()) {
                return Err(invalid(
                    "init.temperature",
                    i.temperature,
                    "must be ≥ 0 and finite",
                ));
            }
            if !(i.t_equil >= 0.0 && i.t_equil.is_finite()) {
                return Err(invalid("init.t_equil", i.t_equil, "must be ≥ 0 and finite"));
            }
            if !(i.dt_equil > 0.0 && i.dt_equil <= DEFAULT_DT_MAX) {
                return Err(invalid(
                    "init.dt_equil",
                    i.dt_equil,
                    format!("must be in (0, {DEFAULT_DT_MAX}]"),
                ));
            }
        }
        if file_init && i.path.is_none() {
            return Err(invalid(
                "init.path",
                "(missing)",
                "kind = \"file\" needs a path to a CSV table",
            ));
        }
        if let Some(b) = i.box_side {
            if !(b > 0.0 && b.is_finite()) {
                return Err(invalid("init.box", b, "must be positive and finite"));
            }
        }
        let f = &self.frames;
        if f.per_decade > 0 && !(f.t_min > 0.0 && f.t_min.is_finite()) {
            return Err(invalid(
                "frames.t_min",
                f.t_min,
                "must be positive and finite",
            ));
        }
        if let Some(t) = f
            .times
            .iter()
            .find(|t| !(t.is_finite() && **t >= 0.0 && **t <= self.t_end))
        {
            return Err(invalid(
                "frames.times",
                t,
                format!("each time must be in [0, t_end = {}]", self.t_end),
            ));
        }
        for w in &f.windows {
            if !(w.start >= 0.0
                && w.end >= w.start
                && w.end <= self.t_end
                && w.every > 0.0
                && w.every.is_finite())
            {
                return Err(invalid(
                    "frames.windows",
                    format!(
                        "{{ start = {}, end = {}, every = {} }}",
                        w.start, w.end, w.every
                    ),
                    format!(
                        "need 0 ≤ start ≤ end ≤ t_end = {} and every > 0",
                        self.t_end
                    ),
                ));
            }
            if (w.end - w.start) / w.every > 1e7 {
                return Err(invalid(
                    "frames.windows",
                    w.every,
                    "at most 10^7 frames per window",
                ));
            }
        }
        let r = &self.record;
        if r.chunk_size < 1024 || r.chunk_size > 1 << 31 {
            return Err(invalid(
                "record.chunk_size",
                r.chunk_size,
                "in [1024, 2^31] bytes",
            ));
        }
        if !(r.flush_seconds > 0.0 && r.flush_seconds.is_finite()) {
            return Err(invalid(
                "record.flush_seconds",
                r.flush_seconds,
                "must be positive and finite",
            ));
        }
        if !(r.checkpoint_every_seconds >= 0.0 && r.checkpoint_every_seconds.is_finite()) {
            return Err(invalid(
                "record.checkpoint_every_seconds",
                r.checkpoint_every_seconds,
                "must be ≥ 0 and finite (0: no checkpoints by wall time)",
            ));
        }
        if r.diagnostics_every == 0 {
            return Err(invalid("record.diagnostics_every", 0, "must be at least 1"));
        }
        let tr = &r.tracers;
        if tr.count > 0 {
            if !file_init && tr.count > self.n {
                return Err(invalid(
                    "record.tracers.count",
                    tr.count,
                    format!("at most n = {}", self.n),
                ));
            }
            if tr.every == 0 {
                return Err(invalid("record.tracers.every", 0, "must be at least 1"));
            }
            if !(tr.radius > 0.0 && tr.radius.is_finite()) {
                return Err(invalid(
                    "record.tracers.radius",
                    tr.radius,
                    "must be positive and finite",
                ));
            }
            if let Some(w) = tr.windows.iter().find(|w| !(w[0] >= 0.0 && w[1] >= w[0])) {
                return Err(invalid(
                    "record.tracers.windows",
                    format!("[{}, {}]", w[0], w[1]),
                    "each window needs 0 ≤ start ≤ end",
                ));
            }
        }
        let n = self.n as usize;
        let config_toml = self.to_toml()?;
        let drag = self.drag_params()?;
        Ok(Plan {
            dim,
            n,
            time_step,
            rkc,
            drag,
            config_toml,
            config: self,
        })
    }
}
