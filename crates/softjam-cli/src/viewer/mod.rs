//! The Rerun viewer: where to send (spawn, connect, save) and how to colour. The logging itself
//! needs the `rerun` cargo feature; without it every viewer flag is refused with a clear error.

#[cfg(feature = "rerun")]
pub mod live;
#[cfg(feature = "rerun")]
pub mod recording;
#[cfg(feature = "rerun")]
pub mod scene;

use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Rerun flags, in the style of Rerun's own examples.
#[derive(Args, Debug, Clone, Default)]
pub struct ViewArgs {
    /// Spawn a Rerun viewer (the `rerun` command on PATH) and stream to it.
    #[arg(long)]
    pub rerun_spawn: bool,
    /// Stream to a running viewer, by default at rerun+http://127.0.0.1:9876/proxy.
    #[arg(long, num_args = 0..=1, default_missing_value = "rerun+http://127.0.0.1:9876/proxy")]
    pub rerun_connect: Option<String>,
    /// Save what the viewer would show as an .rrd file.
    #[arg(long)]
    pub rerun_save: Option<PathBuf>,
    /// Colour the particles by this field.
    #[arg(long, value_enum, default_value_t = Colouring::Speed)]
    pub rerun_colour: Colouring,
}

/// Where the viewer's data goes.
#[derive(Clone, Debug, PartialEq)]
pub enum Target {
    Spawn,
    Connect(String),
    Save(PathBuf),
}

/// The per-particle field that colours the points.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ValueEnum)]
pub enum Colouring {
    /// log10 |v| centred on its most likely value (blue slow, white typical, red fast).
    #[default]
    Speed,
    /// Particle energy V_i on a log scale (grey for particles without contacts).
    Energy,
    /// χ_v: the fastest 10 % dark.
    ChiV,
    /// χ_D²: the 10 % with the largest non-affine D² dark.
    ChiD2,
    /// χ_|V̇|: the 10 % with the largest |dV_i/dt| dark.
    ChiDvdt,
}

impl ViewArgs {
    /// The one target asked for, if any.
    pub fn target(&self) -> anyhow::Result<Option<Target>> {
        let mut t = Vec::new();
        if self.rerun_spawn {
            t.push(Target::Spawn);
        }
        if let Some(u) = &self.rerun_connect {
            t.push(Target::Connect(u.clone()));
        }
        if let Some(p) = &self.rerun_save {
            t.push(Target::Save(p.clone()));
        }
        anyhow::ensure!(
            t.len() <= 1,
            "--rerun-spawn, --rerun-connect and --rerun-save: give at most one"
        );
        let t = t.pop();
        if t.is_some() && !cfg!(feature = "rerun") {
            anyhow::bail!(
                "this softjam was built without the `rerun` feature; rebuild with \
                 `cargo build --release -p softjam-cli --features rerun`"
            );
        }
        Ok(t)
    }
}

#[cfg(feature = "rerun")]
pub use live::Mirror;

/// Without the `rerun` feature there is no mirror: this type cannot be built, and
/// [`ViewArgs::target`] refuses every viewer flag before a run starts.
#[cfg(not(feature = "rerun"))]
pub struct Mirror<const D: usize>(std::convert::Infallible);

#[cfg(not(feature = "rerun"))]
impl<const D: usize> Mirror<D> {
    pub fn start(_: &Target, _: f64, _: &[f64], _: Colouring, _: bool) -> anyhow::Result<Self> {
        anyhow::bail!("this softjam was built without the `rerun` feature")
    }

    pub fn finish(self) -> anyhow::Result<()> {
        match self.0 {}
    }
}

#[cfg(not(feature = "rerun"))]
impl<const D: usize> softjam_core::Observer<D> for Mirror<D> {
    fn diagnostics(
        &mut self,
        _: &softjam_core::Diagnostics,
    ) -> Result<(), softjam_core::ObserverError> {
        match self.0 {}
    }
}
