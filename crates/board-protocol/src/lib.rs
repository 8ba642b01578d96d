//! The binary frame protocol between the PC and the robot's controller board (STM32F4 for the
//! limb, the servo interface for the BWS unit). Specified in `docs/protocol.md`; this crate is
//! its reference implementation: an allocation-free streaming decoder and an encoder into a
//! fixed buffer. It stands alone (CRC and, with the `serde` feature, serialisation), so the
//! fuzzer builds it in seconds and a board's own tools can use it without the server.
//!
//! ```text
//! 0xAA 0x55 | version | type | seq (u16 LE) | len | payload (len bytes) | CRC-16 (u16 LE)
//! ```
//!
//! The CRC is CRC-16/IBM-3740 (CCITT-FALSE: poly 0x1021, init 0xFFFF) over version..payload.

use crc::{Crc, CRC_16_IBM_3740};

pub const SYNC: [u8; 2] = [0xAA, 0x55];
pub const VERSION: u8 = 1;
/// Largest payload of any message.
pub const MAX_PAYLOAD: usize = 64;
/// sync (2) + version, type, seq (2), len (5) + payload + CRC (2).
pub const MAX_FRAME: usize = 2 + 5 + MAX_PAYLOAD + 2;
const HEADER: usize = 7;

const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_3740);

/// Limb board, 1 kHz: encoders, load cells, motor currents, status.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Limb3SensorFrame {
    pub board_time_us: u32,
    pub encoder_counts: [i32; 3],
    /// Raw 24-bit ADC values, sign-extended: cell i's axes at [2i], [2i + 1].
    pub load_cell_raw: [i32; 6],
    pub motor_current_ma: [i16; 3],
    pub status_flags: u16,
}

/// BWS interface: motor encoder, LVDT, rope load cell, servo speed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct BwsSensorFrame {
    pub board_time_us: u32,
    pub motor_counts: i32,
    pub lvdt_raw: i32,
    pub load_cell_raw: i32,
    pub servo_speed_mrad_per_s: i32,
    pub status_flags: u16,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case", tag = "type"))]
pub enum Message {
    /// Board to PC.
    Limb3Sensors(Limb3SensorFrame),
    /// Board to PC.
    BwsSensors(BwsSensorFrame),
    /// PC to board: joint torques in mN m; `enable` false releases the drives.
    Limb3Torque { torque_mnm: [i16; 3], enable: bool },
    /// PC to board: servo set speed (speed mode, as in the BWS seed).
    BwsSpeed { speed_mrad_per_s: i32, enable: bool },
    /// PC to board: sample period and the board's own command watchdog.
    Config {
        sample_period_us: u16,
        watchdog_ms: u16,
    },
    /// Either way: liveness, with the sender's clock.
    Heartbeat { time_us: u32 },
    /// Board to PC: something went wrong on the board.
    Error { code: u16, detail: u16 },
}

impl Message {
    pub fn type_code(&self) -> u8 {
        match self {
            Self::Limb3Sensors(_) => 0x01,
            Self::BwsSensors(_) => 0x02,
            Self::Limb3Torque { .. } => 0x10,
            Self::BwsSpeed { .. } => 0x11,
            Self::Config { .. } => 0x20,
            Self::Heartbeat { .. } => 0x30,
            Self::Error { .. } => 0x7F,
        }
    }

    /// Payload length each type must have.
    pub fn payload_len(type_code: u8) -> Option<usize> {
        Some(match type_code {
            0x01 => 4 + 12 + 24 + 6 + 2,
            0x02 => 4 + 16 + 2,
            0x10 => 7,
            0x11 => 5,
            0x20 => 4,
            0x30 => 4,
            0x7F => 4,
            _ => return None,
        })
    }

    fn write_payload(&self, out: &mut Writer<'_>) {
        match self {
            Self::Limb3Sensors(f) => {
                out.u32(f.board_time_us);
                f.encoder_counts.iter().for_each(|v| out.i32(*v));
                f.load_cell_raw.iter().for_each(|v| out.i32(*v));
                f.motor_current_ma.iter().for_each(|v| out.i16(*v));
                out.u16(f.status_flags);
            }
            Self::BwsSensors(f) => {
                out.u32(f.board_time_us);
                out.i32(f.motor_counts);
                out.i32(f.lvdt_raw);
                out.i32(f.load_cell_raw);
                out.i32(f.servo_speed_mrad_per_s);
                out.u16(f.status_flags);
            }
            Self::Limb3Torque { torque_mnm, enable } => {
                torque_mnm.iter().for_each(|v| out.i16(*v));
                out.u8(u8::from(*enable));
            }
            Self::BwsSpeed {
                speed_mrad_per_s,
                enable,
            } => {
                out.i32(*speed_mrad_per_s);
                out.u8(u8::from(*enable));
            }
            Self::Config {
                sample_period_us,
                watchdog_ms,
            } => {
                out.u16(*sample_period_us);
                out.u16(*watchdog_ms);
            }
            Self::Heartbeat { time_us } => out.u32(*time_us),
            Self::Error { code, detail } => {
                out.u16(*code);
                out.u16(*detail);
            }
        }
    }

    fn read_payload(type_code: u8, p: &[u8]) -> Result<Self, DecodeError> {
        let mut r = Reader { bytes: p, at: 0 };
        let bool_byte = |b: u8| match b {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(DecodeError::BadField),
        };
        Ok(match type_code {
            0x01 => Self::Limb3Sensors(Limb3SensorFrame {
                board_time_us: r.u32(),
                encoder_counts: [r.i32(), r.i32(), r.i32()],
                load_cell_raw: [r.i32(), r.i32(), r.i32(), r.i32(), r.i32(), r.i32()],
                motor_current_ma: [r.i16(), r.i16(), r.i16()],
                status_flags: r.u16(),
            }),
            0x02 => Self::BwsSensors(BwsSensorFrame {
                board_time_us: r.u32(),
                motor_counts: r.i32(),
                lvdt_raw: r.i32(),
                load_cell_raw: r.i32(),
                servo_speed_mrad_per_s: r.i32(),
                status_flags: r.u16(),
            }),
            0x10 => Self::Limb3Torque {
                torque_mnm: [r.i16(), r.i16(), r.i16()],
                enable: bool_byte(r.u8())?,
            },
            0x11 => Self::BwsSpeed {
                speed_mrad_per_s: r.i32(),
                enable: bool_byte(r.u8())?,
            },
            0x20 => Self::Config {
                sample_period_us: r.u16(),
                watchdog_ms: r.u16(),
            },
            0x30 => Self::Heartbeat { time_us: r.u32() },
            0x7F => Self::Error {
                code: r.u16(),
                detail: r.u16(),
            },
            other => return Err(DecodeError::UnknownType(other)),
        })
    }
}

/// One decoded frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Frame {
    pub sequence: u16,
    pub message: Message,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum DecodeError {
    #[error("CRC mismatch")]
    Crc,
    #[error("protocol version {0} is not {VERSION}")]
    Version(u8),
    #[error("unknown message type {0:#04x}")]
    UnknownType(u8),
    #[error("payload length {found} does not fit type {type_code:#04x}")]
    BadLength { type_code: u8, found: u8 },
    #[error("a field holds a value its type does not allow")]
    BadField,
}

/// Encodes `message` as frame `sequence` into `out`; returns the frame's length.
pub fn encode(sequence: u16, message: &Message, out: &mut [u8; MAX_FRAME]) -> usize {
    let mut w = Writer { bytes: out, at: 0 };
    w.u8(SYNC[0]);
    w.u8(SYNC[1]);
    w.u8(VERSION);
    w.u8(message.type_code());
    w.u16(sequence);
    let len_at = w.at;
    w.u8(0);
    message.write_payload(&mut w);
    let payload_len = w.at - HEADER;
    w.bytes[len_at] = payload_len as u8;
    let crc = CRC16.checksum(&w.bytes[2..w.at]);
    w.u16(crc);
    w.at
}

/// Streaming decoder: feed bytes as they arrive, in any chunking. It never allocates; after
/// garbage or a corrupt frame it resynchronises on the next sync pattern, including one that
/// starts inside the bytes it has just rejected.
#[derive(Clone, Debug)]
pub struct Decoder {
    buffer: [u8; MAX_FRAME],
    len: usize,
    /// Bytes taken back from a rejected frame, to be scanned again.
    rescan: [u8; MAX_FRAME],
    rescan_len: usize,
    rescan_at: usize,
    pub stats: DecoderStats,
}

/// What the decoder has seen, for diagnostics.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct DecoderStats {
    pub frames: u64,
    pub errors: u64,
    /// Bytes skipped while looking for a sync pattern.
    pub skipped: u64,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    pub fn new() -> Self {
        Self {
            buffer: [0; MAX_FRAME],
            len: 0,
            rescan: [0; MAX_FRAME],
            rescan_len: 0,
            rescan_at: 0,
            stats: DecoderStats::default(),
        }
    }

    /// Feeds `input`, calling `on_frame` for every complete frame or rejected one, in order.
    pub fn feed(&mut self, input: &[u8], mut on_frame: impl FnMut(Result<Frame, DecodeError>)) {
        for &byte in input {
            self.push(byte, &mut on_frame);
            while self.rescan_at < self.rescan_len {
                let b = self.rescan[self.rescan_at];
                self.rescan_at += 1;
                self.push(b, &mut on_frame);
            }
        }
    }

    fn push(&mut self, byte: u8, on_frame: &mut impl FnMut(Result<Frame, DecodeError>)) {
        match self.len {
            0 => {
                if byte == SYNC[0] {
                    self.buffer[0] = byte;
                    self.len = 1;
                } else {
                    self.stats.skipped += 1;
                }
                return;
            }
            1 => {
                if byte == SYNC[1] {
                    self.buffer[1] = byte;
                    self.len = 2;
                } else {
                    self.stats.skipped += 1;
                    // `0xAA 0xAA 0x55`: the second 0xAA may start the frame.
                    self.len = usize::from(byte == SYNC[0]);
                }
                return;
            }
            _ => {}
        }
        self.buffer[self.len] = byte;
        self.len += 1;
        if self.len == HEADER {
            let (version, type_code, len) = (self.buffer[2], self.buffer[3], self.buffer[6]);
            let early = if version != VERSION {
                Some(DecodeError::Version(version))
            } else {
                match Message::payload_len(type_code) {
                    None => Some(DecodeError::UnknownType(type_code)),
                    Some(expected) if expected != usize::from(len) => {
                        Some(DecodeError::BadLength {
                            type_code,
                            found: len,
                        })
                    }
                    Some(_) => None,
                }
            };
            if let Some(e) = early {
                self.reject(e, on_frame);
            }
            return;
        }
        if self.len < HEADER {
            return;
        }
        let payload_len = usize::from(self.buffer[6]);
        if self.len < HEADER + payload_len + 2 {
            return;
        }
        let end = HEADER + payload_len;
        let crc = u16::from_le_bytes([self.buffer[end], self.buffer[end + 1]]);
        if crc != CRC16.checksum(&self.buffer[2..end]) {
            self.reject(DecodeError::Crc, on_frame);
            return;
        }
        let sequence = u16::from_le_bytes([self.buffer[4], self.buffer[5]]);
        let result = Message::read_payload(self.buffer[3], &self.buffer[HEADER..end])
            .map(|message| Frame { sequence, message });
        self.len = 0;
        match result {
            Ok(f) => {
                self.stats.frames += 1;
                on_frame(Ok(f));
            }
            Err(e) => {
                self.stats.errors += 1;
                on_frame(Err(e));
            }
        }
    }

    /// Reports `error` and scans everything after the rejected frame's first byte again.
    fn reject(
        &mut self,
        error: DecodeError,
        on_frame: &mut impl FnMut(Result<Frame, DecodeError>),
    ) {
        self.stats.errors += 1;
        on_frame(Err(error));
        // Pending rescan bytes come after the ones just buffered.
        let pending = self.rescan_len - self.rescan_at;
        let mut fresh = [0u8; MAX_FRAME];
        let taken = self.len - 1;
        fresh[..taken].copy_from_slice(&self.buffer[1..self.len]);
        let total = (taken + pending).min(MAX_FRAME);
        fresh[taken..total]
            .copy_from_slice(&self.rescan[self.rescan_at..self.rescan_at + (total - taken)]);
        self.rescan = fresh;
        self.rescan_len = total;
        self.rescan_at = 0;
        self.len = 0;
    }
}

struct Writer<'a> {
    bytes: &'a mut [u8; MAX_FRAME],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, b: &[u8]) {
        self.bytes[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u8(&mut self, v: u8) {
        self.put(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.put(&v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.put(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.put(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.put(&v.to_le_bytes());
    }
}

/// Reads fixed-width fields; the caller has checked the payload's length for its type.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        if let Some(src) = self.bytes.get(self.at..self.at + N) {
            out.copy_from_slice(src);
        }
        self.at += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn decode_all(bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(bytes, |f| out.push(f));
        out
    }

    fn frame(seq: u16, m: &Message) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(seq, m, &mut buf);
        buf[..n].to_vec()
    }

    #[test]
    fn crc_is_ccitt_false() {
        // The standard check value of CRC-16/IBM-3740 for "123456789".
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn a_heartbeat_frame_is_byte_for_byte_as_documented() {
        let bytes = frame(
            0x0102,
            &Message::Heartbeat {
                time_us: 0x0A0B0C0D,
            },
        );
        let crc = CRC16
            .checksum(&[0x01, 0x30, 0x02, 0x01, 0x04, 0x0D, 0x0C, 0x0B, 0x0A])
            .to_le_bytes();
        assert_eq!(
            bytes,
            [0xAA, 0x55, 0x01, 0x30, 0x02, 0x01, 0x04, 0x0D, 0x0C, 0x0B, 0x0A, crc[0], crc[1]]
        );
    }

    #[test]
    fn every_encoded_type_has_its_documented_length() {
        let messages = [
            Message::Limb3Sensors(Limb3SensorFrame::default()),
            Message::BwsSensors(BwsSensorFrame::default()),
            Message::Limb3Torque {
                torque_mnm: [1, -2, 3],
                enable: true,
            },
            Message::BwsSpeed {
                speed_mrad_per_s: -5,
                enable: false,
            },
            Message::Config {
                sample_period_us: 1000,
                watchdog_ms: 50,
            },
            Message::Heartbeat { time_us: 7 },
            Message::Error { code: 3, detail: 9 },
        ];
        for m in messages {
            let bytes = frame(1, &m);
            assert_eq!(
                usize::from(bytes[6]),
                Message::payload_len(m.type_code()).unwrap()
            );
            assert!(bytes.len() <= MAX_FRAME);
            assert_eq!(
                decode_all(&bytes),
                vec![Ok(Frame {
                    sequence: 1,
                    message: m
                })]
            );
        }
    }

    #[test]
    fn garbage_and_corrupt_frames_are_reported_and_skipped() {
        let good = frame(5, &Message::Heartbeat { time_us: 1 });
        let mut corrupt = frame(6, &Message::Heartbeat { time_us: 2 });
        corrupt[8] ^= 0x40;
        let mut stream = vec![0x00, 0xAA, 0x13, 0x55];
        stream.extend(&corrupt);
        stream.extend(&good);
        let out = decode_all(&stream);
        assert_eq!(
            out,
            vec![
                Err(DecodeError::Crc),
                Ok(Frame {
                    sequence: 5,
                    message: Message::Heartbeat { time_us: 1 }
                })
            ]
        );
    }

    #[test]
    fn a_sync_pattern_inside_a_rejected_frame_is_found_again() {
        // A truncated frame (its tail lost) followed directly by a complete one: the complete
        // frame's header is swallowed as the truncated one's payload, fails the CRC, and must
        // be found by the rescan.
        let mut truncated = frame(1, &Message::Limb3Sensors(Limb3SensorFrame::default()));
        truncated.truncate(20);
        let good = frame(2, &Message::Heartbeat { time_us: 42 });
        let mut stream = truncated;
        for _ in 0..5 {
            stream.extend(&good);
        }
        let out = decode_all(&stream);
        assert_eq!(out[0], Err(DecodeError::Crc));
        let oks: Vec<Frame> = out.into_iter().filter_map(Result::ok).collect();
        assert_eq!(
            oks.len(),
            5,
            "every frame after the truncated one is recovered"
        );
        assert!(oks
            .iter()
            .all(|f| f.message == Message::Heartbeat { time_us: 42 }));
    }

    #[test]
    fn wrong_version_type_or_length_is_rejected_early() {
        let mut v2 = frame(1, &Message::Heartbeat { time_us: 1 });
        v2[2] = 2;
        assert_eq!(decode_all(&v2)[0], Err(DecodeError::Version(2)));
        let mut unknown = frame(1, &Message::Heartbeat { time_us: 1 });
        unknown[3] = 0x55;
        assert_eq!(decode_all(&unknown)[0], Err(DecodeError::UnknownType(0x55)));
        let mut short = frame(1, &Message::Heartbeat { time_us: 1 });
        short[6] = 3;
        assert_eq!(
            decode_all(&short)[0],
            Err(DecodeError::BadLength {
                type_code: 0x30,
                found: 3
            })
        );
    }

    fn any_message() -> impl Strategy<Value = Message> {
        prop_oneof![
            (
                any::<u32>(),
                prop::array::uniform3(any::<i32>()),
                prop::array::uniform6(any::<i32>()),
                prop::array::uniform3(any::<i16>()),
                any::<u16>()
            )
                .prop_map(|(t, e, l, c, s)| Message::Limb3Sensors(Limb3SensorFrame {
                    board_time_us: t,
                    encoder_counts: e,
                    load_cell_raw: l,
                    motor_current_ma: c,
                    status_flags: s
                })),
            (
                any::<u32>(),
                any::<i32>(),
                any::<i32>(),
                any::<i32>(),
                any::<i32>(),
                any::<u16>()
            )
                .prop_map(|(t, m, x, f, v, s)| Message::BwsSensors(BwsSensorFrame {
                    board_time_us: t,
                    motor_counts: m,
                    lvdt_raw: x,
                    load_cell_raw: f,
                    servo_speed_mrad_per_s: v,
                    status_flags: s
                })),
            (prop::array::uniform3(any::<i16>()), any::<bool>()).prop_map(|(t, e)| {
                Message::Limb3Torque {
                    torque_mnm: t,
                    enable: e,
                }
            }),
            (any::<i32>(), any::<bool>()).prop_map(|(v, e)| Message::BwsSpeed {
                speed_mrad_per_s: v,
                enable: e
            }),
            (any::<u16>(), any::<u16>()).prop_map(|(p, w)| Message::Config {
                sample_period_us: p,
                watchdog_ms: w
            }),
            any::<u32>().prop_map(|t| Message::Heartbeat { time_us: t }),
            (any::<u16>(), any::<u16>()).prop_map(|(c, d)| Message::Error { code: c, detail: d }),
        ]
    }

    proptest! {
        /// Round trip for every type, fed in arbitrary chunks, between noise.
        #[test]
        fn round_trip_in_any_chunking(
            messages in prop::collection::vec((any::<u16>(), any_message()), 1..20),
            chunk in 1usize..40,
            noise in prop::collection::vec(any::<u8>().prop_filter("no sync", |b| *b != 0xAA), 0..10),
        ) {
            let mut stream = noise.clone();
            for (seq, m) in &messages {
                stream.extend(frame(*seq, m));
            }
            let mut d = Decoder::new();
            let mut out = Vec::new();
            for c in stream.chunks(chunk) {
                d.feed(c, |f| out.push(f));
            }
            let expected: Vec<_> = messages.iter().map(|(s, m)| Ok(Frame { sequence: *s, message: *m })).collect();
            prop_assert_eq!(out, expected);
            prop_assert_eq!(d.stats.skipped, noise.len() as u64);
        }

        /// Any single flipped bit in a frame is caught (CRC-16 detects all of them).
        #[test]
        fn a_flipped_bit_never_yields_a_wrong_frame(m in any_message(), bit in 0usize..(MAX_FRAME * 8)) {
            let mut bytes = frame(9, &m);
            let bit = bit % (bytes.len() * 8);
            bytes[bit / 8] ^= 1 << (bit % 8);
            for f in decode_all(&bytes).into_iter().flatten() {
                prop_assert_eq!(f, Frame { sequence: 9, message: m });
            }
        }

        /// Random bytes never panic, and whatever decodes from them passed its CRC.
        #[test]
        fn random_input_is_safe(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
            let mut d = Decoder::new();
            let mut frames = 0u64;
            d.feed(&bytes, |f| if f.is_ok() { frames += 1 });
            prop_assert_eq!(frames, d.stats.frames);
        }
    }
}
