//! `verify` (decode everything) and `stats` (count messages and bytes per topic).

use super::*;

impl Replay {
    /// Decodes every message of every softjam topic, as the readers do, and stops at the first
    /// that does not decode (a truncated file included); the counts of what was read.
    pub fn verify(&self) -> Result<BTreeMap<String, u64>, ReplayError> {
        match self.dim() {
            2 => self.verify_d::<2>(),
            _ => self.verify_d::<3>(),
        }
    }

    fn verify_d<const D: usize>(&self) -> Result<BTreeMap<String, u64>, ReplayError> {
        let mut counts = BTreeMap::new();
        for m in self.raw(|_| true, READ_AHEAD) {
            let (topic, h, data) = m?;
            let t = h.log_time;
            match &*topic {
                topics::FRAMES => drop(self.decode_frame::<D>(&data, t)?),
                topics::TRACERS => drop(self.decode_tracers::<D>(&data, t)?),
                topics::CHECKPOINTS => drop(self.decode_checkpoint::<D>(&data, t)?),
                topics::DIAGNOSTICS => {
                    let w = wire::Diagnostics::decode(&*data)
                        .map_err(|e| self.decode_err(&topic, t, e))?;
                    convert::diagnostics_from_wire(&w);
                }
                topics::HEADER => {
                    wire::RunHeader::decode(&*data).map_err(|e| self.decode_err(&topic, t, e))?;
                }
                _ => {}
            }
            *counts.entry(topic.to_string()).or_insert(0) += 1;
        }
        Ok(counts)
    }

    /// Counts, time span and sizes, from one pass over the readable messages.
    pub fn stats(&self) -> Result<Stats, ReplayError> {
        let mut st = Stats {
            finished: self.finished,
            file_bytes: self.file_bytes(),
            ..Stats::default()
        };
        for s in self.samples()? {
            match s {
                Ok(s) => {
                    let e = st.topics.entry(s.topic.clone()).or_default();
                    e.messages += 1;
                    e.bytes += s.data.len() as u64;
                    st.message_bytes += s.data.len() as u64;
                    let t = s.log_time as f64 * 1e-9;
                    st.t_first = st.t_first.min(t);
                    st.t_last = st.t_last.max(t);
                }
                Err(e @ ReplayError::Truncated { .. }) => st.truncated = Some(e.to_string()),
                Err(e) => return Err(e),
            }
        }
        Ok(st)
    }
}

#[derive(Clone, Debug, Default)]
pub struct TopicStats {
    pub messages: u64,
    pub bytes: u64,
}

#[derive(Clone, Debug)]
pub struct Stats {
    pub topics: BTreeMap<String, TopicStats>,
    pub t_first: f64,
    pub t_last: f64,
    pub message_bytes: u64,
    pub file_bytes: u64,
    pub finished: bool,
    pub truncated: Option<String>,
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            topics: BTreeMap::new(),
            t_first: f64::INFINITY,
            t_last: f64::NEG_INFINITY,
            message_bytes: 0,
            file_bytes: 0,
            finished: false,
            truncated: None,
        }
    }
}
