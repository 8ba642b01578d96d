//! Samples as chunked columns: each chunk is one channel over up to a second of consecutive
//! ticks, stored as little-endian f32. A gap in the ticks (samples the engine could not hand
//! over) starts a new chunk, so a chunk's ticks are always `start_tick .. start_tick + len`.

use serde::Serialize;
use sqlx::{Sqlite, Transaction};
use utoipa::ToSchema;

use super::channels::Channel;
use super::{Store, StoreError};
use crate::engine::core::EngineSample;

/// Ticks per chunk: one second at 1 kHz, so a recorder flushing every second writes whole
/// chunks.
pub const CHUNK_TICKS: usize = 1000;

/// One run of consecutive ticks, every channel.
#[derive(Clone, Debug, PartialEq)]
pub struct Chunk {
    pub start_tick: u64,
    pub columns: Vec<Vec<f32>>,
}

impl Chunk {
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Collects samples into chunks.
pub struct ChunkBuilder {
    channels: &'static [Channel],
    start_tick: u64,
    columns: Vec<Vec<f32>>,
}

impl ChunkBuilder {
    pub fn new(channels: &'static [Channel]) -> Self {
        Self {
            channels,
            start_tick: 0,
            columns: channels
                .iter()
                .map(|_| Vec::with_capacity(CHUNK_TICKS))
                .collect(),
        }
    }

    fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// Adds a sample; returns the chunk it closed, if it did not continue the open one.
    pub fn push(&mut self, s: &EngineSample) -> Option<Chunk> {
        let len = self.len();
        let continues = len > 0 && s.tick == self.start_tick + len as u64;
        let closed = if len > 0 && (!continues || len >= CHUNK_TICKS) {
            self.take()
        } else {
            None
        };
        if self.len() == 0 {
            self.start_tick = s.tick;
        }
        for (column, channel) in self.columns.iter_mut().zip(self.channels) {
            column.push((channel.value)(s) as f32);
        }
        closed
    }

    /// The open chunk, if it has any samples.
    pub fn take(&mut self) -> Option<Chunk> {
        if self.len() == 0 {
            return None;
        }
        let columns = self
            .columns
            .iter_mut()
            .map(|c| std::mem::replace(c, Vec::with_capacity(CHUNK_TICKS)))
            .collect();
        Some(Chunk {
            start_tick: self.start_tick,
            columns,
        })
    }
}

fn encode(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn decode(bytes: &[u8]) -> Result<Vec<f32>, StoreError> {
    if bytes.len() % 4 != 0 {
        return Err(StoreError::Corrupt(format!(
            "a sample chunk of {} bytes",
            bytes.len()
        )));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect())
}

/// Writes chunks inside the caller's transaction.
pub async fn write_chunks(
    tx: &mut Transaction<'_, Sqlite>,
    session_id: i64,
    chunks: &[Chunk],
) -> Result<(), StoreError> {
    for chunk in chunks {
        for (channel, column) in chunk.columns.iter().enumerate() {
            sqlx::query(
                "INSERT INTO sample_chunks (session_id, channel, start_tick, len, data)
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(session_id)
            .bind(channel as i64)
            .bind(chunk.start_tick as i64)
            .bind(column.len() as i64)
            .bind(encode(column))
            .execute(&mut **tx)
            .await?;
        }
    }
    Ok(())
}

/// One channel over a window: every sample, or a min/max envelope per bucket when decimated
/// (so no peak hides between plotted points).
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Series {
    pub name: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub values: Option<Vec<f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<Vec<f32>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<Vec<f32>>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct SampleWindow {
    /// Session time of each point (of each bucket's first sample when decimated).
    pub t_s: Vec<f64>,
    pub series: Vec<Series>,
    pub decimated: bool,
    /// Samples in the window before decimation.
    pub samples: usize,
}

/// What to read: channel numbers with their names, ticks `from..to`.
pub struct WindowQuery<'a> {
    pub session_id: i64,
    pub channels: &'a [(usize, String)],
    pub first_tick: u64,
    pub tick_hz: f64,
    pub from_tick: u64,
    pub to_tick: u64,
    /// Decimate to at most this many buckets when the window has more samples.
    pub max_points: Option<usize>,
}

type ChunkRow = (i64, i64, i64, Vec<u8>);

impl Store {
    async fn chunks_in(&self, q: &WindowQuery<'_>) -> Result<Vec<ChunkRow>, StoreError> {
        let numbers: Vec<i64> = q.channels.iter().map(|(n, _)| *n as i64).collect();
        Ok(sqlx::query_as(
            "SELECT channel, start_tick, len, data FROM sample_chunks
             WHERE session_id = ? AND channel IN (SELECT value FROM json_each(?))
               AND start_tick < ? AND start_tick + len > ?
             ORDER BY channel, start_tick",
        )
        .bind(q.session_id)
        .bind(serde_json::to_string(&numbers)?)
        .bind(q.to_tick as i64)
        .bind(q.from_tick as i64)
        .fetch_all(self.pool())
        .await?)
    }

    /// Ticks `from..to` of the listed channels.
    pub async fn sample_window(&self, q: &WindowQuery<'_>) -> Result<SampleWindow, StoreError> {
        let rows = self.chunks_in(q).await?;
        // Every channel is written in the same chunks, so the first channel's ticks are
        // every channel's ticks.
        let mut ticks: Vec<u64> = Vec::new();
        let mut columns: Vec<Vec<f32>> = vec![Vec::new(); q.channels.len()];
        for (channel, start, len, data) in rows {
            let Some(slot) = q.channels.iter().position(|(n, _)| *n as i64 == channel) else {
                continue;
            };
            let values = decode(&data)?;
            if values.len() as i64 != len {
                return Err(StoreError::Corrupt(format!(
                    "chunk at tick {start} holds {} values, not {len}",
                    values.len()
                )));
            }
            for (i, v) in values.into_iter().enumerate() {
                let tick = start as u64 + i as u64;
                if tick < q.from_tick || tick >= q.to_tick {
                    continue;
                }
                if slot == 0 {
                    ticks.push(tick);
                }
                columns[slot].push(v);
            }
        }
        if columns.iter().any(|c| c.len() != ticks.len()) {
            return Err(StoreError::Corrupt(
                "channels of one session hold different numbers of samples".into(),
            ));
        }
        let samples = ticks.len();
        let time = |tick: u64| (tick.saturating_sub(q.first_tick)) as f64 / q.tick_hz;
        let names = q.channels.iter().map(|(_, name)| name.clone());
        match q.max_points {
            Some(max) if samples > max && max > 0 => {
                let span = (q.to_tick - q.from_tick).max(1) as f64;
                let bucket_of =
                    |tick: u64| (((tick - q.from_tick) as f64 / span) * max as f64) as usize;
                let mut t_s = Vec::with_capacity(max);
                let mut starts = Vec::with_capacity(max);
                let mut last_bucket = usize::MAX;
                for (i, tick) in ticks.iter().enumerate() {
                    let b = bucket_of(*tick);
                    if b != last_bucket {
                        last_bucket = b;
                        t_s.push(time(*tick));
                        starts.push(i);
                    }
                }
                starts.push(samples);
                let series = names
                    .zip(columns)
                    .map(|(name, column)| {
                        let (min, max): (Vec<f32>, Vec<f32>) = starts
                            .windows(2)
                            .map(|w| envelope(&column[w[0]..w[1]]))
                            .unzip();
                        Series {
                            name,
                            values: None,
                            min: Some(min),
                            max: Some(max),
                        }
                    })
                    .collect();
                Ok(SampleWindow {
                    t_s,
                    series,
                    decimated: true,
                    samples,
                })
            }
            _ => Ok(SampleWindow {
                t_s: ticks.into_iter().map(time).collect(),
                series: names
                    .zip(columns)
                    .map(|(name, column)| Series {
                        name,
                        values: Some(column),
                        min: None,
                        max: None,
                    })
                    .collect(),
                decimated: false,
                samples,
            }),
        }
    }
}

/// Smallest and largest value; NaN (a channel with no value then, such as trajectory time
/// outside a Run) is skipped unless it is all there is.
fn envelope(values: &[f32]) -> (f32, f32) {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for v in values {
        if *v < lo {
            lo = *v;
        }
        if *v > hi {
            hi = *v;
        }
    }
    if lo > hi {
        (f32::NAN, f32::NAN)
    } else {
        (lo, hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::mode::DeviceKind;
    use crate::store::channels::of_device;

    fn sample(tick: u64, q: f64) -> EngineSample {
        let mut s = EngineSample {
            tick,
            ..Default::default()
        };
        s.bws.x = q;
        s
    }

    #[test]
    fn chunks_close_when_full_and_at_gaps() {
        let mut b = ChunkBuilder::new(of_device(DeviceKind::Bws));
        let mut closed = Vec::new();
        for tick in (0..1500).chain(1600..1700) {
            closed.extend(b.push(&sample(tick, tick as f64)));
        }
        closed.extend(b.take());
        let shape: Vec<(u64, usize)> = closed.iter().map(|c| (c.start_tick, c.len())).collect();
        assert_eq!(shape, [(0, 1000), (1000, 500), (1600, 100)]);
        let x = 2; // bws/x
        assert_eq!(closed[2].columns[x][5], 1605.0);
        assert!(b.take().is_none());
    }

    #[test]
    fn encoding_round_trips_and_rejects_a_torn_blob() {
        let values = [0.0f32, -1.5, f32::NAN, 3.25e-7];
        let back = decode(&encode(&values)).unwrap();
        assert_eq!(back[1], -1.5);
        assert!(back[2].is_nan());
        assert_eq!(back[3], 3.25e-7);
        assert!(decode(&[0, 1, 2]).is_err());
    }

    #[test]
    fn envelope_keeps_the_extremes_and_skips_nan() {
        assert_eq!(envelope(&[1.0, f32::NAN, -2.0, 0.5]), (-2.0, 1.0));
        assert!(envelope(&[f32::NAN]).0.is_nan());
    }
}
