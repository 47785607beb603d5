//! Initial conditions (MODEL.md, "Initial conditions"): `uniform`, `thermal-swell` and `file`.

use crate::config::{ConfigError, InitKind, Plan};
use crate::system::{Noise, System};
use softjam_core::rng::{uniform, Purpose};
use softjam_core::{box_length, species_radii, PeriodicBox, Vector};
use std::path::Path;

/// A configuration in identity order, before any dynamics.
#[derive(Clone, Debug)]
pub struct Configuration<const D: usize> {
    pub box_side: f64,
    pub positions: Vec<Vector<D>>,
    pub radii: Vec<f64>,
}

/// Reads or generates the configuration the plan asks for. For `file`, this is where a
/// malformed table is reported, before any output exists.
pub fn configuration<const D: usize>(plan: &Plan) -> Result<Configuration<D>, ConfigError> {
    let c = &plan.config;
    match c.init.kind {
        InitKind::Uniform | InitKind::ThermalSwell => {
            let radii = species_radii(plan.n);
            let l = box_length(D, &radii, c.phi);
            Ok(Configuration {
                box_side: l,
                positions: uniform_positions::<D>(plan.n, l, c.seed),
                radii,
            })
        }
        InitKind::File => {
            let path = c
                .init
                .path
                .as_deref()
                .ok_or_else(|| ConfigError::InitFile {
                    path: String::new(),
                    reason: "no path".into(),
                })?;
            let (positions, radii) = read_table::<D>(path)?;
            let l = match c.init.box_side {
                Some(b) => b,
                None => box_length(D, &radii, c.phi),
            };
            if let Some((i, j)) = coincident(&positions, l) {
                return Err(ConfigError::InitFile {
                    path: path.display().to_string(),
                    reason: format!(
                        "data rows {} and {} (counting from 1) sit at the same position in the \
                         periodic box of side {l}: the force between them has no direction",
                        i + 1,
                        j + 1
                    ),
                });
            }
            Ok(Configuration {
                box_side: l,
                positions,
                radii,
            })
        }
    }
}

/// Builds the t = 0 system: for `thermal-swell`, equilibrates at φ₀ and temperature T with
/// Euler–Maruyama noise in the final box, then swells every radius by (φ/φ₀)^(1/d).
pub fn initial_system<const D: usize>(
    plan: &Plan,
    conf: &Configuration<D>,
) -> Result<System<D>, ConfigError> {
    let c = &plan.config;
    let bx = PeriodicBox::<D>::new(conf.box_side);
    // The box comes from φ, or from `init.box_side` when a table gives it.
    let box_err = |e: softjam_core::NeighbourError| match c.init.box_side {
        Some(b) if c.init.kind == InitKind::File => ConfigError::Invalid {
            field: "init.box_side",
            value: b.to_string(),
            allowed: e.to_string(),
        },
        _ => ConfigError::Invalid {
            field: "phi",
            value: c.phi.to_string(),
            allowed: e.to_string(),
        },
    };
    if c.init.kind != InitKind::ThermalSwell {
        return System::new(bx, &conf.positions, &conf.radii, c.skin).map_err(box_err);
    }
    let shrink = (c.init.phi0 / c.phi).powf(1.0 / D as f64);
    let small: Vec<f64> = conf.radii.iter().map(|r| r * shrink).collect();
    let mut s = System::new(bx, &conf.positions, &small, c.skin).map_err(box_err)?;
    let steps = (c.init.t_equil / c.init.dt_equil).ceil() as u64;
    for step in 0..steps {
        s.compute_forces();
        let noise = Noise {
            seed: c.seed,
            step,
            temperature: c.init.temperature,
            purpose: softjam_core::rng::Purpose::ThermalNoise,
        };
        s.advance(c.init.dt_equil, Some(noise)).map_err(box_err)?;
    }
    s.scale_radii(1.0 / shrink).map_err(box_err)?;
    Ok(s)
}

/// Two rows at exactly the same place once wrapped into the box, if any (lowest rows first).
fn coincident<const D: usize>(positions: &[Vector<D>], l: f64) -> Option<(usize, usize)> {
    let key = |x: &Vector<D>| -> [u64; D] {
        std::array::from_fn(|k| {
            let w = x[k].rem_euclid(l);
            // −0 and +0, and L itself, are the same place.
            (if w == 0.0 || w == l { 0.0 } else { w }).to_bits()
        })
    };
    // Each key once: sorting by a computed key would form it O(n log n) times.
    let mut keyed: Vec<([u64; D], usize)> = positions
        .iter()
        .enumerate()
        .map(|(i, x)| (key(x), i))
        .collect();
    keyed.sort_unstable();
    keyed
        .windows(2)
        .filter(|w| w[0].0 == w[1].0)
        .map(|w| (w[0].1, w[1].1))
        .min()
}

/// Positions i.i.d. uniform in [0, L)^d, a pure function of (seed, particle, axis).
pub fn uniform_positions<const D: usize>(n: usize, l: f64, seed: u64) -> Vec<Vector<D>> {
    (0..n)
        .map(|i| {
            let mut x = [0.0; D];
            for k in 0..D {
                x[k] = uniform(seed, Purpose::InitialPosition, 0, (i * D + k) as u64) * l;
            }
            x
        })
        .collect()
}

/// A table with columns x, y[, z] and radius (other columns are ignored): Parquet when the
/// file name ends in `.parquet` (with the `parquet` feature), CSV otherwise.
pub fn read_table<const D: usize>(path: &Path) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    if path.extension().is_some_and(|e| e == "parquet") {
        return read_parquet::<D>(path);
    }
    read_csv::<D>(path)
}

#[cfg(feature = "parquet")]
fn read_parquet<const D: usize>(path: &Path) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    let bytes = std::fs::read(path).map_err(|e| ConfigError::InitFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    parquet_table::<D>(&bytes, &path.display().to_string())
}

/// An initial table in Parquet from its bytes (`name` stands for the file in messages).
/// Polars' reader can panic on a corrupt file instead of returning an error ("thrift bool
/// field", slice ranges past the end: 1 in 30 randomly mutated small tables): that panic is
/// caught here and reported as what it is, a file that cannot be read.
#[cfg(feature = "parquet")]
pub fn parquet_table<const D: usize>(
    bytes: &[u8],
    name: &str,
) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    let fail = |reason: String| ConfigError::InitFile {
        path: name.to_string(),
        reason,
    };
    // The reader's panic is an answer here, not a bug of this program: keep its message off
    // stderr while it reads (the hook is the process's, restored right after).
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let read = std::panic::catch_unwind(|| parquet_columns::<D>(bytes));
    std::panic::set_hook(hook);
    let (cols, radii) = match read {
        Ok(r) => r.map_err(fail)?,
        Err(p) => {
            let what = p
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| p.downcast_ref::<&str>().copied())
                .unwrap_or("no message");
            return Err(fail(format!(
                "not a readable Parquet table (the reader failed: {what})"
            )));
        }
    };
    if let Some((k, r)) = radii.iter().enumerate().find(|(_, r)| **r <= 0.0) {
        return Err(fail(format!("row {k}: `radius` = {r} must be positive")));
    }
    if radii.len() < 2 {
        return Err(fail(format!(
            "needs at least 2 particles, found {}",
            radii.len()
        )));
    }
    let pos = (0..radii.len())
        .map(|i| {
            let mut x = [0.0; D];
            for k in 0..D {
                x[k] = cols[k][i];
            }
            x
        })
        .collect();
    Ok((pos, radii))
}

/// The axis columns and the radii of a Parquet table, each checked finite.
#[cfg(feature = "parquet")]
#[allow(clippy::type_complexity)]
fn parquet_columns<const D: usize>(bytes: &[u8]) -> Result<(Vec<Vec<f64>>, Vec<f64>), String> {
    use polars::prelude::*;
    crate::parquet_footer::check(bytes)?;
    let df = ParquetReader::new(std::io::Cursor::new(bytes))
        .finish()
        .map_err(|e| e.to_string())?;
    let column = |name: &str| -> Result<Vec<f64>, String> {
        let c = df.column(name).map_err(|_| {
            format!(
                "no column `{name}` (found: {})",
                df.get_column_names()
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        let c = c
            .cast(&DataType::Float64)
            .map_err(|e| format!("column `{name}`: {e}"))?;
        let ca = c
            .f64()
            .map_err(|e| format!("column `{name}`: {e}"))?
            .clone();
        (0..ca.len())
            .map(|k| match ca.get(k) {
                Some(v) if v.is_finite() => Ok(v),
                other => Err(format!(
                    "row {k}: `{name}` = {other:?} is not a finite number"
                )),
            })
            .collect()
    };
    let axes = ["x", "y", "z"];
    let cols: Vec<Vec<f64>> = (0..D).map(|k| column(axes[k])).collect::<Result<_, _>>()?;
    let radii = column("radius")?;
    // A corrupt file can give columns of different lengths (found by the init_parquet fuzz
    // target: an empty `x` beside two radii).
    for (k, c) in cols.iter().enumerate() {
        if c.len() != radii.len() {
            return Err(format!(
                "column `{}` has {} rows but `radius` has {} (a corrupt table)",
                axes[k],
                c.len(),
                radii.len()
            ));
        }
    }
    Ok((cols, radii))
}

#[cfg(not(feature = "parquet"))]
fn read_parquet<const D: usize>(path: &Path) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    Err(ConfigError::InitFile {
        path: path.display().to_string(),
        reason: "this build reads CSV only (softjam-sim's `parquet` feature is off)".into(),
    })
}

fn read_csv<const D: usize>(path: &Path) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    let file = std::fs::File::open(path).map_err(|e| ConfigError::InitFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    // The csv reader buffers its input itself.
    csv_table::<D>(file, &path.display().to_string())
}

/// An initial table in CSV from any reader (`name` stands for the file in messages).
pub fn csv_table<const D: usize>(
    input: impl std::io::Read,
    name: &str,
) -> Result<(Vec<Vector<D>>, Vec<f64>), ConfigError> {
    let fail = |reason: String| ConfigError::InitFile {
        path: name.to_string(),
        reason,
    };
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(input);
    let headers = rd.headers().map_err(|e| fail(e.to_string()))?.clone();
    let axes = ["x", "y", "z"];
    let col = |name: &str| {
        headers.iter().position(|h| h == name).ok_or_else(|| {
            fail(format!(
                "no column `{name}` (found: {})",
                headers.iter().collect::<Vec<_>>().join(", ")
            ))
        })
    };
    let mut cols = [0usize; D];
    for k in 0..D {
        cols[k] = col(axes[k])?;
    }
    let rc = col("radius")?;
    let mut pos = Vec::new();
    let mut radii = Vec::new();
    for (row, rec) in rd.records().enumerate() {
        let rec = rec.map_err(|e| fail(e.to_string()))?;
        let num = |c: usize, name: &str| -> Result<f64, ConfigError> {
            let s = rec.get(c).unwrap_or("");
            let v: f64 = s
                .parse()
                .map_err(|_| fail(format!("row {}: `{name}` = {s:?} is not a number", row + 2)))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(fail(format!(
                    "row {}: `{name}` = {v} is not finite",
                    row + 2
                )))
            }
        };
        let mut x = [0.0; D];
        for k in 0..D {
            x[k] = num(cols[k], axes[k])?;
        }
        let r = num(rc, "radius")?;
        if r <= 0.0 {
            return Err(fail(format!(
                "row {}: `radius` = {r} must be positive",
                row + 2
            )));
        }
        pos.push(x);
        radii.push(r);
    }
    if pos.len() < 2 {
        return Err(fail(format!(
            "needs at least 2 particles, found {}",
            pos.len()
        )));
    }
    Ok((pos, radii))
}
