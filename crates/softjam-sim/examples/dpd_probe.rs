use softjam_sim::init::{configuration, initial_system};
use softjam_sim::{run, Diagnostics, DragKind, Observer, ObserverError, RunConfig, Schedule};
use std::sync::atomic::AtomicBool;
struct P;
impl Observer<2> for P {
    fn diagnostics(&mut self, d: &Diagnostics) -> Result<(), ObserverError> {
        if d.step % 20 == 0 { println!("{} t={:.4} dt={:.3e} E={:.6e} vmax={:.3e} vrms={:.3e} pow={:.3e} dvdt={:.3e} it={} res={:.1e} z={:.2}", d.step, d.t, d.dt, d.energy, d.v_max, d.v_rms, d.power, d.dv_dt, d.cg_iterations, d.cg_residual, d.z); }
        Ok(())
    }
}
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let zeta0: f64 = a[1].parse().unwrap();
    let steps: u64 = a[2].parse().unwrap();
    let n: u64 = a.get(3).map_or(1024, |s| s.parse().unwrap());
    let mut c = RunConfig { n, phi: 0.9, seed: 2, t_end: 1e9, steps: Some(steps), drag: DragKind::Dpd, ..RunConfig::default() };
    c.dpd.zeta0 = zeta0;
    if let Ok(t) = std::env::var("TOL") { c.dpd.tolerance = t.parse().unwrap(); }
    if let Ok(t) = std::env::var("A") { c.a = t.parse().unwrap(); }
    if zeta0 < 0.0 { c.drag = DragKind::Solvent; c.dpd.zeta0 = 0.0; }
    let plan = c.validate().unwrap();
    let conf = configuration::<2>(&plan).unwrap();
    let mut sys = initial_system(&plan, &conf).unwrap();
    let t0 = std::time::Instant::now();
    let s = run(&plan, &mut sys, &Schedule::new(vec![]), &mut [&mut P], &AtomicBool::new(false), Default::default()).unwrap();
    eprintln!("{:?} {:.2}s", s.t, t0.elapsed().as_secs_f64());
}
