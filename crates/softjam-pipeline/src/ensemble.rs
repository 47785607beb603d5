//! Tables across the runs of a pipeline. Every analysis table of every run goes into one long
//! table with the run's sweep parameters as columns (the format Polars, pandas and seaborn
//! users plot directly), and the runs that differ only in their seed form a group whose
//! ensemble mean ± standard error of the fitted exponents and a few late-time numbers are
//! tabulated. Everything here is read back from the cached per-run tables, in plan order, so a
//! rerun writes the same bytes.

use crate::figure::FigureError;
use crate::plan::{group_of, Plan, RunItem};
use polars::prelude::*;
use std::path::{Path, PathBuf};

fn fail(path: &Path, reason: impl std::fmt::Display) -> FigureError {
    FigureError::Table {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

fn read_df(path: &Path) -> Result<DataFrame, FigureError> {
    let f = std::fs::File::open(path).map_err(|e| fail(path, e))?;
    ParquetReader::new(f).finish().map_err(|e| fail(path, e))
}

fn write_df(df: &mut DataFrame, path: &Path) -> Result<(), FigureError> {
    let tmp = path.with_extension("parquet.partial");
    let f = std::fs::File::create(&tmp).map_err(|e| fail(&tmp, e))?;
    ParquetWriter::new(f)
        .finish(df)
        .map_err(|e| fail(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| fail(path, e))
}

/// The variant label of a run (`variant=<label>` in its run label), or "".
fn variant_of(label: &str) -> String {
    label
        .split(',')
        .find_map(|p| p.strip_prefix("variant="))
        .unwrap_or("")
        .to_string()
}

/// The run's parameters as constant columns of `height` rows.
fn run_columns(r: &RunItem, height: usize) -> Vec<Column> {
    let c = &r.config;
    let s = |name: &str, v: String| Column::new(name.into(), vec![v; height]);
    vec![
        s("run", r.label.clone()),
        s("group", group_of(&r.label)),
        s("variant", variant_of(&r.label)),
        Column::new("dim".into(), vec![c.dim; height]),
        Column::new("n".into(), vec![c.n; height]),
        Column::new("phi".into(), vec![c.phi; height]),
        Column::new("seed".into(), vec![c.seed; height]),
        s("integrator", format!("{:?}", c.integrator).to_lowercase()),
        Column::new("a".into(), vec![c.a; height]),
        Column::new("tol".into(), vec![c.rkc.tol_for(c.dim); height]),
        Column::new("temperature".into(), vec![c.temperature; height]),
        s("norm", c.rkc.norm.to_string()),
        s("drag", format!("{:?}", c.drag).to_lowercase()),
        Column::new(
            "zeta0".into(),
            vec![
                if c.drag == softjam_sim::DragKind::Dpd {
                    c.dpd.zeta0
                } else {
                    f64::NAN
                };
                height
            ],
        ),
    ]
}

/// Stacks tables whose columns may differ (a DPD run's `decay` has three more): the union of
/// the columns in order of first appearance, null where a table lacks one.
fn stack(frames: Vec<DataFrame>, out: &Path) -> Result<Option<DataFrame>, FigureError> {
    let mut schema: Vec<(PlSmallStr, DataType)> = Vec::new();
    for df in &frames {
        for c in df.columns() {
            if !schema.iter().any(|(n, _)| n == c.name()) {
                schema.push((c.name().clone(), c.dtype().clone()));
            }
        }
    }
    let mut all: Option<DataFrame> = None;
    for df in frames {
        let h = df.height();
        let cols: Vec<Column> = schema
            .iter()
            .map(|(name, dtype)| match df.column(name) {
                Ok(c) => c.clone(),
                Err(_) => Column::full_null(name.clone(), h, dtype),
            })
            .collect();
        let df = DataFrame::new_infer_height(cols).map_err(|e| fail(out, e))?;
        all = Some(match all {
            None => df,
            Some(mut acc) => {
                acc.vstack_mut(&df).map_err(|e| fail(out, e))?;
                acc
            }
        });
    }
    Ok(all)
}

/// For every analysis kind and every table it writes: `<out>/<table>.parquet`, the rows of all
/// runs in plan order with the run's columns in front. Returns the paths written.
pub fn combine(
    plan: &Plan,
    table_dir: impl Fn(&str) -> PathBuf,
    out: &Path,
) -> Result<Vec<PathBuf>, FigureError> {
    let mut written = Vec::new();
    let mut kinds: Vec<&str> = Vec::new();
    for a in &plan.analyses {
        if !kinds.contains(&a.spec.kind.as_str()) {
            kinds.push(&a.spec.kind);
        }
    }
    for kind in kinds {
        let items: Vec<_> = plan
            .analyses
            .iter()
            .filter(|a| a.spec.kind == kind)
            .collect();
        let Some(first) = items.first() else { continue };
        let mut names: Vec<String> = std::fs::read_dir(table_dir(&first.key))
            .map_err(|e| fail(&table_dir(&first.key), e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter_map(|n| n.strip_suffix(".parquet").map(str::to_string))
            .collect();
        names.sort();
        for name in names {
            let mut frames = Vec::new();
            for a in &items {
                let run = plan
                    .runs
                    .iter()
                    .find(|r| r.key == a.run_key)
                    .ok_or_else(|| fail(out, format!("analysis {} has no run", a.key)))?;
                let path = table_dir(&a.key).join(format!("{name}.parquet"));
                if !path.exists() {
                    continue; // e.g. a fit that had too few points in this run
                }
                let df = read_df(&path)?;
                let mut cols = run_columns(run, df.height());
                cols.extend(df.columns().iter().cloned());
                frames.push(DataFrame::new_infer_height(cols).map_err(|e| fail(&path, e))?);
            }
            let p = out.join(format!("{name}.parquet"));
            if let Some(mut df) = stack(frames, &p)? {
                df.align_chunks_par();
                write_df(&mut df, &p)?;
                written.push(p);
            }
        }
    }
    Ok(written)
}

/// One number of one run, for the ensemble table.
struct Value {
    group: String,
    quantity: &'static str,
    value: f64,
}

/// Mean and standard error of the mean (NaN with fewer than two values).
pub fn mean_stderr(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

fn column_f64(df: &DataFrame, name: &str, path: &Path) -> Result<Vec<f64>, FigureError> {
    let c = df
        .column(name)
        .map_err(|e| fail(path, e))?
        .cast(&DataType::Float64)
        .map_err(|e| fail(path, e))?;
    let ca = c.f64().map_err(|e| fail(path, e))?.clone();
    Ok((0..ca.len())
        .map(|k| ca.get(k).unwrap_or(f64::NAN))
        .collect())
}

fn column_str(df: &DataFrame, name: &str, path: &Path) -> Result<Vec<String>, FigureError> {
    let c = df.column(name).map_err(|e| fail(path, e))?;
    let ca = c.str().map_err(|e| fail(path, e))?;
    Ok((0..ca.len())
        .map(|k| ca.get(k).unwrap_or("").to_string())
        .collect())
}

/// The value nearest to `t` in x (by ratio), with its y.
fn nearest(x: &[f64], y: &[f64], t: f64) -> Option<f64> {
    x.iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && **a > 0.0 && b.is_finite())
        .min_by(|a, b| (a.0 / t).ln().abs().total_cmp(&(b.0 / t).ln().abs()))
        .map(|p| *p.1)
}

/// Per run, the numbers the ensemble table compares: α of v_rms and of −dV/dt and V at the
/// end (decay), γ of l*(χ_v) (correlate), the mean and spread of log10 |v| at the frame
/// nearest `t_ref` (speeds), the MSD at the waiting time and lag nearest `t_ref` and the lag
/// where ν falls through 1 at that waiting time (msd's `msd_crossing`).
fn values(
    plan: &Plan,
    table_dir: &impl Fn(&str) -> PathBuf,
    t_ref: f64,
) -> Result<Vec<Value>, FigureError> {
    let mut out = Vec::new();
    for a in &plan.analyses {
        let Some(run) = plan.runs.iter().find(|r| r.key == a.run_key) else {
            continue;
        };
        let group = group_of(&run.label);
        let dir = table_dir(&a.key);
        let mut push = |quantity: &'static str, value: f64| {
            out.push(Value {
                group: group.clone(),
                quantity,
                value,
            })
        };
        match a.spec.kind.as_str() {
            "decay" => {
                let p = dir.join("decay_fits.parquet");
                let df = read_df(&p)?;
                let q = column_str(&df, "quantity", &p)?;
                let alpha = column_f64(&df, "alpha", &p)?;
                for (q, al) in q.iter().zip(alpha) {
                    match q.as_str() {
                        "v_rms" => push("alpha_v_rms", al),
                        "minus_dV_dt" => push("alpha_minus_dV_dt", al),
                        _ => {}
                    }
                }
                let p = dir.join("decay.parquet");
                let df = read_df(&p)?;
                if let Some(v) = column_f64(&df, "V", &p)?.last() {
                    push("V_end", *v);
                }
            }
            "correlate" => {
                let p = dir.join("l_star_fit.parquet");
                if p.exists() {
                    let df = read_df(&p)?;
                    if let Some(g) = column_f64(&df, "gamma", &p)?.first() {
                        push("gamma_l_star_chi_v", *g);
                    }
                }
            }
            "speeds" => {
                let p = dir.join("speeds.parquet");
                let df = read_df(&p)?;
                let (t, x, pdf) = (
                    column_f64(&df, "t", &p)?,
                    column_f64(&df, "log10_v", &p)?,
                    column_f64(&df, "pdf", &p)?,
                );
                if let Some(tn) = nearest(&t, &t, t_ref) {
                    let rows: Vec<(f64, f64)> = t
                        .iter()
                        .zip(x.iter().zip(&pdf))
                        .filter(|(a, _)| **a == tn)
                        .map(|(_, (x, p))| (*x, *p))
                        .collect();
                    let w: f64 = rows.iter().map(|r| r.1).sum();
                    let m = rows.iter().map(|r| r.0 * r.1).sum::<f64>() / w;
                    let sd = (rows.iter().map(|r| (r.0 - m).powi(2) * r.1).sum::<f64>() / w).sqrt();
                    push("mean_log10_v_at_t_ref", m);
                    push("sd_log10_v_at_t_ref", sd);
                }
            }
            "msd" => {
                let p = dir.join("msd.parquet");
                let df = read_df(&p)?;
                let (tw, dt, msd) = (
                    column_f64(&df, "t_w", &p)?,
                    column_f64(&df, "dt", &p)?,
                    column_f64(&df, "msd", &p)?,
                );
                if let Some(w) = nearest(&tw, &tw, t_ref) {
                    let (d, m): (Vec<f64>, Vec<f64>) = tw
                        .iter()
                        .zip(dt.iter().zip(&msd))
                        .filter(|(a, _)| **a == w)
                        .map(|(_, (d, m))| (*d, *m))
                        .unzip();
                    if let Some(v) = nearest(&d, &m, t_ref) {
                        push("msd_at_t_ref", v);
                    }
                    let p = dir.join("msd_crossing.parquet");
                    let df = read_df(&p)?;
                    let (tw2, lag) = (
                        column_f64(&df, "t_w", &p)?,
                        column_f64(&df, "nu_below_1_lag", &p)?,
                    );
                    if let Some(v) = tw2.iter().zip(&lag).find(|(a, _)| **a == w) {
                        push("nu_below_1_lag_at_t_ref", *v.1);
                    }
                }
            }
            _ => {}
        }
    }
    Ok(out)
}

/// Per group and quantity: mean, standard error and the number of seeds, and with a
/// `reference` group, z = (mean − mean_ref) / √(se² + se_ref²) and whether |z| ≤ 2. Written
/// to `<out>/ensemble.parquet` and `.csv` (small, for committing beside a figure).
pub fn ensemble(
    plan: &Plan,
    table_dir: impl Fn(&str) -> PathBuf,
    out: &Path,
    t_ref: f64,
    reference: Option<&str>,
) -> Result<DataFrame, FigureError> {
    let vals = values(plan, &table_dir, t_ref)?;
    let mut keys: Vec<(String, &'static str)> = Vec::new();
    for v in &vals {
        if !keys.iter().any(|k| k.0 == v.group && k.1 == v.quantity) {
            keys.push((v.group.clone(), v.quantity));
        }
    }
    let stats = |g: &str, q: &str| {
        let xs: Vec<f64> = vals
            .iter()
            .filter(|v| v.group == g && v.quantity == q && v.value.is_finite())
            .map(|v| v.value)
            .collect();
        let (m, se) = mean_stderr(&xs);
        (m, se, xs.len() as u32)
    };
    let mut c: (
        Vec<String>,
        Vec<String>,
        Vec<f64>,
        Vec<f64>,
        Vec<u32>,
        Vec<f64>,
        Vec<bool>,
    ) = Default::default();
    for (g, q) in &keys {
        let (m, se, k) = stats(g, q);
        let z = reference.map_or(f64::NAN, |r| {
            let (mr, ser, _) = stats(r, q);
            (m - mr) / (se * se + ser * ser).sqrt()
        });
        c.0.push(g.clone());
        c.1.push(q.to_string());
        c.2.push(m);
        c.3.push(se);
        c.4.push(k);
        c.5.push(z);
        c.6.push(z.abs() <= 2.0);
    }
    let mut df = DataFrame::new_infer_height(vec![
        Column::new("group".into(), c.0),
        Column::new("quantity".into(), c.1),
        Column::new("mean".into(), c.2),
        Column::new("stderr".into(), c.3),
        Column::new("seeds".into(), c.4),
        Column::new("z_vs_reference".into(), c.5),
        Column::new("within_2_se".into(), c.6),
    ])
    .map_err(|e| fail(out, e))?;
    write_df(&mut df, &out.join("ensemble.parquet"))?;
    let p = out.join("ensemble.csv");
    let f = std::fs::File::create(&p).map_err(|e| fail(&p, e))?;
    CsvWriter::new(f).finish(&mut df).map_err(|e| fail(&p, e))?;
    Ok(df)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_with_different_columns_stack_with_nulls() {
        let a = DataFrame::new_infer_height(vec![
            Column::new("t".into(), vec![1.0, 2.0]),
            Column::new("v".into(), vec![0.5, 0.25]),
        ])
        .expect("a");
        let b = DataFrame::new_infer_height(vec![
            Column::new("t".into(), vec![3.0]),
            Column::new("v".into(), vec![0.125]),
            Column::new("cg".into(), vec![7u32]),
        ])
        .expect("b");
        let df = stack(vec![a, b], Path::new("x.parquet"))
            .expect("stacks")
            .expect("rows");
        assert_eq!(df.height(), 3);
        let cg = df.column("cg").expect("cg");
        assert_eq!(cg.null_count(), 2);
        assert_eq!(cg.u32().expect("u32").get(2), Some(7));
        assert_eq!(
            df.column("t").expect("t").f64().expect("f64").get(2),
            Some(3.0)
        );
    }

    #[test]
    fn groups_drop_the_seed_and_stats_are_the_textbook_ones() {
        assert_eq!(
            group_of("variant=rkc,phi=0.9,seed=3"),
            "variant=rkc,phi=0.9"
        );
        assert_eq!(group_of("seed=3"), "all");
        assert_eq!(variant_of("variant=rkc,seed=3"), "rkc");
        let (m, se) = mean_stderr(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        // sample variance 5/3, se = sqrt(5/3 / 4)
        assert!((se - (5.0f64 / 12.0).sqrt()).abs() < 1e-15);
        assert!(mean_stderr(&[1.0]).1.is_nan());
    }
}
