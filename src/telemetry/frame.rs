//! Live frames: every tick since the previous frame for the channels a client chose, or,
//! when a frame would carry more ticks than the client wants points, a min/max envelope per
//! bucket, so no peak hides between frames. JSON with numeric arrays, or a compact binary
//! form for many channels.

use serde::Serialize;

use crate::engine::core::EngineSample;
use crate::store::channels::Channel;

pub struct FrameBuilder {
    channels: Vec<&'static Channel>,
    names: Vec<&'static str>,
    max_points: Option<usize>,
    tick_hz: f64,
    ticks: Vec<u64>,
    columns: Vec<Vec<f32>>,
    lost_ticks: u64,
}

/// One frame, ready to encode.
#[derive(Debug, Serialize)]
pub struct Frame {
    #[serde(rename = "type")]
    pub kind: &'static str,
    pub seq: u64,
    pub first_tick: u64,
    pub last_tick: u64,
    /// Ticks in the frame (before any decimation).
    pub count: usize,
    /// Ticks this client missed since the previous frame: the engine's own drops, and
    /// frames this client was too slow to take.
    pub lost_ticks: u64,
    /// Frames not sent to this client since the previous one because it read too slowly.
    pub dropped_frames: u64,
    /// When the newest of these samples left the engine's queue (Unix time, microseconds).
    pub drained_at_us: i64,
    pub decimated: bool,
    /// Engine time of each tick, or of each bucket's first tick.
    pub t_s: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<serde_json::Map<String, serde_json::Value>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<serde_json::Map<String, serde_json::Value>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<serde_json::Map<String, serde_json::Value>>,
    #[serde(skip)]
    pub columns: Vec<Vec<f32>>,
    #[serde(skip)]
    pub names: Vec<&'static str>,
}

impl FrameBuilder {
    pub fn new(channels: Vec<&'static Channel>, max_points: Option<usize>, tick_hz: f64) -> Self {
        Self {
            names: channels.iter().map(|c| c.name).collect(),
            columns: vec![Vec::new(); channels.len()],
            channels,
            max_points,
            tick_hz,
            ticks: Vec::new(),
            lost_ticks: 0,
        }
    }

    pub fn push(&mut self, s: &EngineSample) {
        self.lost_ticks += s.dropped_before;
        self.ticks.push(s.tick);
        for (column, channel) in self.columns.iter_mut().zip(&self.channels) {
            column.push((channel.value)(s) as f32);
        }
    }

    /// Ticks this client will not get (its broadcast queue overflowed, or a frame was
    /// dropped).
    pub fn lose(&mut self, ticks: u64) {
        self.lost_ticks += ticks;
    }

    pub fn pending(&self) -> usize {
        self.ticks.len()
    }

    /// Discards what has been collected, counting it as lost.
    pub fn drop_pending(&mut self) -> usize {
        let n = self.ticks.len();
        self.ticks.clear();
        self.columns.iter_mut().for_each(Vec::clear);
        self.lost_ticks += n as u64;
        n
    }

    /// The frame of everything collected since the last one, or `None` if nothing was.
    pub fn take(&mut self, seq: u64, dropped_frames: u64, drained_at_us: i64) -> Option<Frame> {
        let (&first_tick, &last_tick) = (self.ticks.first()?, self.ticks.last()?);
        let count = self.ticks.len();
        let time = |tick: u64| tick as f64 / self.tick_hz;
        let lost_ticks = std::mem::take(&mut self.lost_ticks);
        let names = self.names.clone();
        let mut frame = Frame {
            kind: "frame",
            seq,
            first_tick,
            last_tick,
            count,
            lost_ticks,
            dropped_frames,
            drained_at_us,
            decimated: false,
            t_s: Vec::new(),
            series: None,
            min: None,
            max: None,
            columns: Vec::new(),
            names,
        };
        match self.max_points {
            Some(max) if count > max && max > 0 => {
                // Buckets of equal tick count; each keeps its extremes.
                let per = count.div_ceil(max);
                frame.decimated = true;
                frame.t_s = self.ticks.iter().step_by(per).map(|t| time(*t)).collect();
                let mut mins = Vec::with_capacity(self.columns.len());
                let mut maxs = Vec::with_capacity(self.columns.len());
                for column in &self.columns {
                    let (lo, hi): (Vec<f32>, Vec<f32>) = column
                        .chunks(per)
                        .map(|c| {
                            c.iter()
                                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
                                    (lo.min(*v), hi.max(*v))
                                })
                        })
                        .unzip();
                    mins.push(lo);
                    maxs.push(hi);
                }
                frame.min = Some(to_map(&frame.names, &mins));
                frame.max = Some(to_map(&frame.names, &maxs));
                frame.columns = mins.into_iter().chain(maxs).collect();
            }
            _ => {
                frame.t_s = self.ticks.iter().map(|t| time(*t)).collect();
                frame.series = Some(to_map(&frame.names, &self.columns));
                frame.columns = std::mem::take(&mut self.columns);
                self.columns = vec![Vec::new(); self.channels.len()];
            }
        }
        self.ticks.clear();
        self.columns.iter_mut().for_each(Vec::clear);
        Some(frame)
    }
}

fn to_map(names: &[&str], columns: &[Vec<f32>]) -> serde_json::Map<String, serde_json::Value> {
    names
        .iter()
        .zip(columns)
        .map(|(n, c)| {
            let values = c
                .iter()
                .map(|v| {
                    serde_json::Number::from_f64(f64::from(*v))
                        .map_or(serde_json::Value::Null, serde_json::Value::Number)
                })
                .collect();
            ((*n).to_owned(), serde_json::Value::Array(values))
        })
        .collect()
}

impl Frame {
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// `u32` header length, the header (this frame's JSON without its arrays, plus
    /// `channels`), then `t_s` as f64 and each column as f32, little-endian; decimated
    /// frames carry every channel's minima, then every channel's maxima.
    pub fn to_binary(&self) -> Vec<u8> {
        #[derive(Serialize)]
        struct Header<'a> {
            #[serde(flatten)]
            frame: &'a Frame,
            channels: &'a [&'static str],
            points: usize,
        }
        let bare = Frame {
            t_s: Vec::new(),
            series: None,
            min: None,
            max: None,
            columns: Vec::new(),
            names: Vec::new(),
            ..*self
        };
        let header = serde_json::to_vec(&Header {
            frame: &bare,
            channels: &self.names,
            points: self.t_s.len(),
        })
        .unwrap_or_default();
        let mut out = Vec::with_capacity(
            4 + header.len() + self.t_s.len() * 8 + self.columns.len() * self.t_s.len() * 4,
        );
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        out.extend_from_slice(&header);
        for t in &self.t_s {
            out.extend_from_slice(&t.to_le_bytes());
        }
        for column in &self.columns {
            for v in column {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::mode::DeviceKind;
    use crate::store::channels::of_device;

    fn knee(tick: u64, q: f64) -> EngineSample {
        let mut s = EngineSample {
            tick,
            ..Default::default()
        };
        s.limb.q[1] = q;
        s
    }

    fn builder(max_points: Option<usize>) -> FrameBuilder {
        let knee_q = of_device(DeviceKind::Limb3)
            .iter()
            .find(|c| c.name == "limb3/knee/q")
            .unwrap();
        FrameBuilder::new(vec![knee_q], max_points, 1000.0)
    }

    #[test]
    fn a_frame_carries_every_tick_since_the_last() {
        let mut b = builder(None);
        assert!(b.take(0, 0, 0).is_none());
        for k in 0..17 {
            b.push(&knee(100 + k, k as f64));
        }
        let f = b.take(1, 0, 0).unwrap();
        assert_eq!((f.first_tick, f.last_tick, f.count), (100, 116, 17));
        assert_eq!(f.series.as_ref().unwrap()["limb3/knee/q"][16], 16.0);
        assert_eq!(f.t_s[0], 0.1);
        assert!(b.take(2, 0, 0).is_none());
    }

    #[test]
    fn decimation_keeps_a_one_tick_spike() {
        let mut b = builder(Some(10));
        for k in 0..1000 {
            b.push(&knee(k, if k == 537 { 2.5 } else { 0.1 }));
        }
        let f = b.take(1, 0, 0).unwrap();
        assert!(f.decimated);
        assert_eq!(f.t_s.len(), 10);
        let max: Vec<f64> = f.max.as_ref().unwrap()["limb3/knee/q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(max[5], 2.5);
        assert!((max[4] - 0.1).abs() < 1e-6);
    }

    #[test]
    fn the_binary_form_holds_the_same_numbers() {
        let mut b = builder(None);
        for k in 0..5 {
            b.push(&knee(k, 0.25 * k as f64));
        }
        let f = b.take(3, 0, 0).unwrap();
        let bytes = f.to_binary();
        let len = u32::from_le_bytes(bytes[0..4].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[4..4 + len]).unwrap();
        assert_eq!(header["seq"], 3);
        assert_eq!(header["channels"][0], "limb3/knee/q");
        let body = &bytes[4 + len..];
        let t4 = f64::from_le_bytes(body[32..40].try_into().unwrap());
        assert_eq!(t4, 0.004);
        let q4 = f32::from_le_bytes(body[40 + 16..40 + 20].try_into().unwrap());
        assert_eq!(q4, 1.0);
    }

    #[test]
    fn losses_are_counted_and_reported_once() {
        let mut b = builder(None);
        let mut s = knee(10, 0.0);
        s.dropped_before = 3;
        b.push(&s);
        b.lose(20);
        assert_eq!(b.take(1, 2, 0).unwrap().lost_ticks, 23);
        b.push(&knee(11, 0.0));
        assert_eq!(b.drop_pending(), 1);
        b.push(&knee(12, 0.0));
        assert_eq!(b.take(2, 0, 0).unwrap().lost_ticks, 1);
    }
}
