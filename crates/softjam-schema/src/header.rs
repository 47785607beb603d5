//! The run header between its application type ([`softjam_core::RunHeader`]) and the wire.

use crate::wire;
use softjam_core::header::{RecordingSchedule, TracerWindow, Units};
use softjam_core::RunHeader;

pub fn header_to_wire(h: &RunHeader) -> wire::RunHeader {
    wire::RunHeader {
        format_version: h.format_version,
        softjam_version: h.softjam_version.clone(),
        git_commit: h.git_commit.clone(),
        config_toml: h.config_toml.clone(),
        seed: h.seed,
        dim: h.dim,
        n: h.n,
        box_side: h.box_side,
        phi: h.phi,
        radii: h.radii.clone(),
        units: h.units.as_ref().map(|u| wire::Units {
            length: u.length.clone(),
            time: u.time.clone(),
            energy: u.energy.clone(),
        }),
        schedule: h.schedule.as_ref().map(|s| wire::RecordingSchedule {
            frame_times: s.frame_times.clone(),
            diagnostics_every: s.diagnostics_every,
            tracers_every: s.tracers_every,
            tracer_windows: s
                .tracer_windows
                .iter()
                .map(|w| wire::Window {
                    t_start: w.t_start,
                    t_end: w.t_end,
                    every: w.every,
                })
                .collect(),
            checkpoint_every_steps: s.checkpoint_every_steps,
        }),
        position_convention: h.position_convention.clone(),
        velocity_precision: h.velocity_precision.clone(),
        log_time_convention: h.log_time_convention.clone(),
        tracer_ids: h.tracer_ids.clone(),
        t_start: h.t_start,
        step_start: h.step_start,
    }
}

pub fn header_from_wire(w: wire::RunHeader) -> RunHeader {
    RunHeader {
        format_version: w.format_version,
        softjam_version: w.softjam_version,
        git_commit: w.git_commit,
        config_toml: w.config_toml,
        seed: w.seed,
        dim: w.dim,
        n: w.n,
        box_side: w.box_side,
        phi: w.phi,
        radii: w.radii,
        units: w.units.map(|u| Units {
            length: u.length,
            time: u.time,
            energy: u.energy,
        }),
        schedule: w.schedule.map(|s| RecordingSchedule {
            frame_times: s.frame_times,
            diagnostics_every: s.diagnostics_every,
            tracers_every: s.tracers_every,
            tracer_windows: s
                .tracer_windows
                .into_iter()
                .map(|w| TracerWindow {
                    t_start: w.t_start,
                    t_end: w.t_end,
                    every: w.every,
                })
                .collect(),
            checkpoint_every_steps: s.checkpoint_every_steps,
        }),
        position_convention: w.position_convention,
        velocity_precision: w.velocity_precision,
        log_time_convention: w.log_time_convention,
        tracer_ids: w.tracer_ids,
        t_start: w.t_start,
        step_start: w.step_start,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field survives the trip (a field added to one side and not the other fails to
    /// compile in the struct literals above; this checks that none is dropped on the way).
    #[test]
    fn round_trip_keeps_every_field() {
        let h = RunHeader {
            format_version: 3,
            softjam_version: "v".into(),
            git_commit: "c".into(),
            config_toml: "n = 2".into(),
            seed: 9,
            dim: 3,
            n: 2,
            box_side: 4.5,
            phi: 0.7,
            radii: vec![1.0, 1.4],
            units: Some(Units {
                length: "l".into(),
                time: "t".into(),
                energy: "e".into(),
            }),
            schedule: Some(RecordingSchedule {
                frame_times: vec![1.0, 10.0],
                diagnostics_every: 2,
                tracers_every: 5,
                tracer_windows: vec![TracerWindow {
                    t_start: 1.0,
                    t_end: 2.0,
                    every: 0.5,
                }],
                checkpoint_every_steps: 100,
            }),
            position_convention: "p".into(),
            velocity_precision: "f32".into(),
            log_time_convention: "lt".into(),
            tracer_ids: vec![1],
            t_start: 0.25,
            step_start: 7,
        };
        assert_eq!(header_from_wire(header_to_wire(&h)), h);
    }
}
