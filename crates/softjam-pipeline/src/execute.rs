//! Executing a plan: runs (concurrently within the cores, each by `softjam-sim`), analyses
//! (each by `softjam-analyze`), figures, tables across runs, the run index and the manifest.
//! Each step is skipped when its artefact is there with its key; the front end
//! (`softjam-pipeline run`) parses the file and reports.

use crate::plan::{AnalysisItem, FigureItem, RunItem};
use crate::Plan;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum ExecuteError {
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("{what} failed:\n{stderr}")]
    Child { what: String, stderr: String },
    #[error("{out} is in use by another softjam-pipeline run (pid {pid}): wait for it, or give this one another --out")]
    Locked { out: String, pid: String },
    #[error("{0}")]
    Figure(#[from] crate::figure::FigureError),
    #[error("{0}")]
    Plan(String),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ExecuteError {
    let what = what.into();
    move |source| ExecuteError::Io { what, source }
}

/// How [`Executor::run`] executes a plan.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// Print the plan and stop.
    pub dry_run: bool,
    /// Execute only the run with this index in the plan (a Slurm array task), nothing else.
    pub only_run: Option<usize>,
    /// Threads per run (default: the cores shared among the concurrent runs).
    pub threads: Option<usize>,
}

/// The two programs a plan's steps run, and where its progress lines go.
pub struct Executor<'a> {
    pub sim: PathBuf,
    pub analyze: PathBuf,
    /// A line of progress (from several threads at once while runs go on).
    pub say: &'a (dyn Fn(&str) + Sync),
    /// A line about something that went wrong and was recovered from.
    pub warn: &'a (dyn Fn(&str) + Sync),
}

/// The output folder: `out`, or results/<pipeline name>.
pub fn out_dir(plan: &Plan, out: Option<&Path>) -> PathBuf {
    out.map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("results").join(&plan.name))
}

fn exec(mut c: Command, what: &str) -> Result<(), ExecuteError> {
    die_with_parent(&mut c);
    let o = c.output().map_err(io(format!("cannot start {what}")))?;
    if !o.status.success() {
        return Err(ExecuteError::Child {
            what: what.to_string(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        });
    }
    Ok(())
}

/// A simulator or analysis that outlives a killed pipeline would go on writing into the
/// folder while a rerun writes the same files: on Linux the child gets SIGKILL when the
/// pipeline (the thread that started it, which waits for it) dies, however it dies.
fn die_with_parent(c: &mut Command) {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: runs in the child between fork and exec; prctl is async-signal-safe and
        // touches no memory shared with the parent.
        #[allow(unsafe_code)]
        unsafe {
            c.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) == -1 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = c;
}

struct Dirs {
    runs: PathBuf,
    tables: PathBuf,
    figures: PathBuf,
}

impl Dirs {
    fn run(&self, key: &str) -> PathBuf {
        self.runs.join(format!("{key}.mcap"))
    }
    fn table(&self, key: &str) -> PathBuf {
        self.tables.join(key)
    }
    fn figure(&self, name: &str) -> PathBuf {
        self.figures.join(format!("{name}.svg"))
    }
}

/// One pipeline at a time in an output folder: a second one would redo the first's work
/// beside it and race on its tables. The lock (an advisory lock on `<out>/.lock`, holding
/// the pid for the message) goes with the process, however it ends, so a killed run leaves
/// nothing to clean up.
fn lock_out(out: &Path) -> Result<std::fs::File, ExecuteError> {
    use std::io::Write;
    let path = out.join(".lock");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(io(format!("cannot open {}", path.display())))?;
    match f.try_lock() {
        Ok(()) => {
            f.set_len(0)
                .and_then(|()| writeln!(f, "{}", std::process::id()))
                .map_err(io(format!("cannot write {}", path.display())))?;
            Ok(f)
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            Err(ExecuteError::Locked {
                out: out.display().to_string(),
                pid: holder.trim().to_string(),
            })
        }
        Err(std::fs::TryLockError::Error(e)) => {
            Err(io(format!("cannot lock {}", path.display()))(e))
        }
    }
}

impl Executor<'_> {
    /// Executes `plan` into `out`: what is cached is skipped, the rest done in order.
    pub fn run(&self, plan: &Plan, out: &Path, opt: RunOptions) -> Result<(), ExecuteError> {
        let say = self.say;
        let d = Dirs {
            runs: out.join("runs"),
            tables: out.join("tables"),
            figures: out.join("figures"),
        };
        let dry_run = opt.dry_run;
        let done_run = |r: &RunItem| d.run(&r.key).exists();
        let done_analysis = |k: &str| d.table(k).join("DONE").exists();
        let done_figure = |f: &FigureItem| {
            std::fs::read_to_string(d.figure(&f.spec.name).with_extension("key"))
                .is_ok_and(|k| k == f.key)
        };
        if dry_run {
            say(&format!("pipeline {} → {}", plan.name, out.display()));
            for r in &plan.runs {
                say(&format!(
                    "run       {:<16} {:<28} {}",
                    r.key,
                    r.label,
                    if done_run(r) { "cached" } else { "to do" }
                ));
            }
            for a in &plan.analyses {
                say(&format!(
                    "analysis  {:<16} {:<28} {}",
                    a.key,
                    format!("{} of {}", a.spec.kind, a.run_key),
                    if done_analysis(&a.key) {
                        "cached"
                    } else {
                        "to do"
                    }
                ));
            }
            for f in &plan.figures {
                say(&format!(
                    "figure    {:<16} {:<28} {}",
                    f.key,
                    f.spec.name,
                    if done_figure(f) { "cached" } else { "to do" }
                ));
            }
            return Ok(());
        }
        for p in [&d.runs, &d.tables, &d.figures] {
            std::fs::create_dir_all(p).map_err(io(format!("cannot create {}", p.display())))?;
        }
        // Slurm's --only-run tasks share the folder by design; a whole pipeline holds it.
        let _lock = match opt.only_run {
            None => Some(lock_out(out)?),
            Some(_) => None,
        };
        let mut wall: BTreeMap<String, f64> = previous_walls(&out.join("manifest.json"));
        // Runs: as many at once as there are cores, each with an equal share of threads.
        if let Some(k) = opt.only_run {
            let r = plan.runs.get(k).ok_or_else(|| {
                ExecuteError::Plan(format!(
                    "--only-run {k}: the plan has runs 0..={} only",
                    plan.runs.len().saturating_sub(1)
                ))
            })?;
            if done_run(r) {
                say(&format!("run {} ({}) is cached", r.label, r.key));
            } else {
                let threads = opt.threads.unwrap_or(0);
                self.one_run(&d, r, threads)?;
                say(&format!("run {} ({}) finished", r.label, r.key));
            }
            return Ok(());
        }
        let todo: Vec<&RunItem> = plan.runs.iter().filter(|r| !done_run(r)).collect();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let slots = todo.len().clamp(1, cores);
        let threads = opt.threads.unwrap_or((cores / slots).max(1));
        let queue = Mutex::new(todo.iter().enumerate().collect::<Vec<_>>());
        let results: Mutex<Vec<Result<(String, f64), ExecuteError>>> = Mutex::new(Vec::new());
        let total = todo.len();
        std::thread::scope(|s| {
            for _ in 0..slots {
                s.spawn(|| loop {
                    // A poisoned lock still holds a whole Vec (push and pop do not unwind halfway).
                    let next = queue.lock().unwrap_or_else(|p| p.into_inner()).pop();
                    let Some((k, r)) = next else { break };
                    say(&format!(
                        "run {}/{total} {} ({}) started, {threads} threads",
                        k + 1,
                        r.label,
                        r.key
                    ));
                    let t0 = Instant::now();
                    let res = self
                        .one_run(&d, r, threads)
                        .map(|()| (r.key.clone(), t0.elapsed().as_secs_f64()));
                    if res.is_ok() {
                        say(&format!(
                            "run {}/{total} {} finished in {:.1} s",
                            k + 1,
                            r.label,
                            t0.elapsed().as_secs_f64()
                        ));
                    }
                    results.lock().unwrap_or_else(|p| p.into_inner()).push(res);
                });
            }
        });
        let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
        if results.len() != total {
            return Err(ExecuteError::Plan(format!(
                "only {} of the {total} runs reported back (a run thread stopped early)",
                results.len()
            )));
        }
        for r in results {
            let (k, w) = r?;
            wall.insert(k, w);
        }
        // A run simulated now (its recording was missing) invalidates the tables made from the old
        // one, whatever their DONE marks say.
        let fresh: std::collections::BTreeSet<&str> = todo.iter().map(|r| r.key.as_str()).collect();
        let stale =
            |a: &&AnalysisItem| !done_analysis(&a.key) || fresh.contains(a.run_key.as_str());
        for a in plan.analyses.iter().filter(stale) {
            let t0 = Instant::now();
            let dir = d.table(&a.key);
            let _ = std::fs::remove_dir_all(&dir);
            let mut c = Command::new(&self.analyze);
            c.arg(&a.spec.kind)
                .arg(d.run(&a.run_key))
                .arg("--out")
                .arg(&dir)
                .args(&a.spec.args);
            exec(
                c,
                &format!("softjam-analyze {} of run {}", a.spec.kind, a.run_key),
            )?;
            std::fs::write(dir.join("DONE"), &a.key)
                .map_err(io(format!("cannot write {}", dir.join("DONE").display())))?;
            wall.insert(a.key.clone(), t0.elapsed().as_secs_f64());
            say(&format!(
                "analysis {} of {} done in {:.1} s",
                a.spec.kind,
                a.run_key,
                t0.elapsed().as_secs_f64()
            ));
        }
        for f in plan.figures.iter().filter(|f| !done_figure(f)) {
            let t0 = Instant::now();
            draw(&d, f)?;
            let key = d.figure(&f.spec.name).with_extension("key");
            std::fs::write(&key, &f.key).map_err(io(format!("cannot write {}", key.display())))?;
            wall.insert(f.key.clone(), t0.elapsed().as_secs_f64());
            say(&format!(
                "figure {} (and .png) written",
                d.figure(&f.spec.name).display()
            ));
        }
        // Tables across runs, rebuilt from the cached per-run ones every time (cheap, and the same
        // bytes when nothing changed).
        let combined = crate::ensemble::combine(plan, |k| d.table(k), &d.tables)?;
        if !combined.is_empty() {
            crate::ensemble::ensemble(
                plan,
                |k| d.table(k),
                &d.tables,
                plan.ensemble.t_ref,
                plan.ensemble.reference.as_deref(),
            )?;
            say(&format!(
            "combined tables: {} in {}, with ensemble.parquet/.csv (mean ± standard error over seeds)",
            combined.len(),
            d.tables.display()
        ));
        }
        write_run_index(&d.runs.join("index.csv"), plan)?;
        write_manifest(&out.join("manifest.json"), plan, &d, &wall)?;
        say(&format!("manifest {}", out.join("manifest.json").display()));
        Ok(())
    }

    fn one_run(&self, d: &Dirs, r: &RunItem, threads: usize) -> Result<(), ExecuteError> {
        let sim = &self.sim;
        let cfg = d.runs.join(format!("{}.toml", r.key));
        let text = r
            .config
            .to_toml()
            .map_err(|e| ExecuteError::Plan(format!("run {} ({}): {e}", r.label, r.key)))?;
        std::fs::write(&cfg, text).map_err(io(format!("cannot write {}", cfg.display())))?;
        let partial = d.runs.join(format!("{}.mcap.partial", r.key));
        // A run an earlier execution left unfinished (killed, or the session ended) continues
        // from its last checkpoint, with the same bits as an uninterrupted run; one that cannot
        // be resumed is started again.
        if partial.exists() {
            let mut c = Command::new(sim);
            c.args(["resume", "--quiet", "--threads", &threads.to_string()])
                .arg(&partial);
            match exec(c, &format!("resume of run {} ({})", r.label, r.key)) {
                Ok(()) => {
                    return std::fs::rename(&partial, d.run(&r.key))
                        .map_err(io(format!("cannot rename {}", partial.display())));
                }
                Err(e) => {
                    (self.warn)(&format!("{e}\nstarting run {} ({}) again", r.label, r.key));
                    let _ = std::fs::remove_file(&partial);
                }
            }
        }
        let mut c = Command::new(sim);
        c.args([
            "run",
            "--quiet",
            "--threads",
            &threads.to_string(),
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&partial);
        exec(c, &format!("run {} ({})", r.label, r.key))?;
        std::fs::rename(&partial, d.run(&r.key))
            .map_err(io(format!("cannot rename {}", partial.display())))
    }
}

fn draw(d: &Dirs, f: &FigureItem) -> Result<(), ExecuteError> {
    let stem = d.figures.join(&f.spec.name);
    crate::figures::draw(f, |key| d.table(key), &stem)?;
    Ok(())
}

fn previous_walls(p: &Path) -> BTreeMap<String, f64> {
    let Ok(text) = std::fs::read_to_string(p) else {
        return BTreeMap::new();
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return BTreeMap::new();
    };
    v["artefacts"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| Some((x["key"].as_str()?.to_string(), x["wall_s"].as_f64()?)))
                .collect()
        })
        .unwrap_or_default()
}

/// runs/index.csv: each run's label beside its content key (the recording's file name).
fn write_run_index(p: &Path, plan: &Plan) -> Result<(), ExecuteError> {
    let mut text = String::from("label,key,recording\n");
    for r in &plan.runs {
        text.push_str(&format!("\"{}\",{},{}.mcap\n", r.label, r.key, r.key));
    }
    std::fs::write(p, text).map_err(io(format!("cannot write {}", p.display())))
}

fn write_manifest(
    p: &Path,
    plan: &Plan,
    d: &Dirs,
    wall: &BTreeMap<String, f64>,
) -> Result<(), ExecuteError> {
    let arts: Vec<serde_json::Value> = plan
        .artefacts()
        .into_iter()
        .map(|a| {
            let path = if a.kind == "run" {
                d.run(&a.key)
            } else if a.kind.starts_with("analysis") {
                d.table(&a.key)
            } else {
                d.figure(&a.name)
            };
            serde_json::json!({
                "kind": a.kind, "name": a.name, "key": a.key, "inputs": a.inputs,
                "path": path.display().to_string(), "softjam_version": env!("CARGO_PKG_VERSION"),
                "wall_s": wall.get(&a.key).copied(),
            })
        })
        .collect();
    let m =
        serde_json::json!({ "pipeline": plan.name, "labels": plan.labels(), "artefacts": arts });
    let text = serde_json::to_string_pretty(&m)
        .map_err(|e| ExecuteError::Plan(format!("manifest: {e}")))?;
    std::fs::write(p, text).map_err(io(format!("cannot write {}", p.display())))
}
