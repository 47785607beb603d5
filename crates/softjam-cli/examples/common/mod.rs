//! What the kernel examples share: their arguments and the peer protocol's state.
use softjam_core::{box_length, species_radii, PeriodicBox};
use softjam_sim::init::uniform_positions;
use softjam_sim::System;

pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// Argument `k` as a number, `default` when it is not given.
pub fn arg(k: usize, default: usize) -> Result<usize, Error> {
    Ok(std::env::args().nth(k).map_or(Ok(default), |s| s.parse())?)
}

/// Minor page faults of this process so far (getrusage: a system call, cheap enough to
/// read around every step, where parsing /proc/self/stat took tens of microseconds).
#[allow(dead_code)] // each example includes this module; not all of them count faults
pub fn minflt() -> u64 {
    let mut u = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a whole rusage into the buffer it is given, which is one
    // (zeroed, so valid as a rusage even if the call failed).
    #[allow(unsafe_code)]
    let u = unsafe {
        libc::getrusage(libc::RUSAGE_SELF, u.as_mut_ptr());
        u.assume_init()
    };
    u.ru_minflt as u64
}

/// N particles in d = D at packing fraction φ (the protocol's cases: φ = 0.9 in d = 2, 0.7 in
/// d = 3) from the uniform start after the peer protocol's 100 warm-up steps (Δt = 0.05,
/// skin 0.3), on a pool of `threads`, handed to `f` on that pool.
pub fn peer_state<const D: usize, T: Send>(
    n: usize,
    threads: usize,
    phi: f64,
    f: impl FnOnce(System<D>) -> Result<T, Error> + Send,
) -> Result<T, Error> {
    let radii = species_radii(n);
    let l = box_length(D, &radii, phi);
    let pos = uniform_positions::<D>(n, l, 0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    pool.install(|| {
        let mut sys = System::new(PeriodicBox::<D>::new(l), &pos, &radii, 0.3)?;
        for _ in 0..100 {
            sys.forces_and_advance(0.05)?;
        }
        f(sys)
    })
}
