//! MAVLink 2 framing: a streaming [`Decoder`] that counts every kind of bad byte, and an
//! [`Encoder`] that numbers, checksums and (optionally) signs outgoing frames.
//!
//! The decoder is written here rather than taken from `mavlink::MavlinkReader` because the link
//! needs the error counts (CRC, unknown id, bad signature, garbage bytes) for its health report
//! and must never block on a partial frame. It accepts MAVLink 1 and 2 frames; invalid candidates
//! are retried from their second byte, so a frame marker hidden in garbage or in a truncated frame
//! cannot swallow the intact frame behind it.

use std::sync::{Arc, OnceLock};

use mavlink::{
    MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, MessageData, calculate_crc,
};

use crate::MavMessage;
use crate::signing::Signing;

/// Start-of-frame marker of MAVLink 2.
const STX_V2: u8 = 0xFD;
/// Start-of-frame marker of MAVLink 1.
const STX_V1: u8 = 0xFE;
/// MAVLink 2 header length including the marker [bytes].
const V2_HEADER: usize = 10;
/// MAVLink 1 header length including the marker [bytes].
const V1_HEADER: usize = 6;
/// Checksum length [bytes].
const CRC_LEN: usize = 2;
/// Signature trailer length (link id, 48-bit timestamp, 48-bit signature) [bytes].
pub const SIGNATURE_LEN: usize = 13;
/// Incompatibility flag: the frame carries a signature.
const IFLAG_SIGNED: u8 = 0x01;
/// Longest possible MAVLink 2 frame [bytes].
pub const MAX_FRAME_LEN: usize = V2_HEADER + 255 + CRC_LEN + SIGNATURE_LEN;
/// Framing overhead of an unsigned MAVLink 2 frame (header + checksum) [bytes].
pub const V2_OVERHEAD: usize = V2_HEADER + CRC_LEN;

/// One decoded frame: sender, sequence number and message.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Sender system id.
    pub system_id: u8,
    /// Sender component id.
    pub component_id: u8,
    /// Sender's frame sequence number (wraps at 256).
    pub sequence: u8,
    /// MAVLink protocol version of the frame.
    pub version: MavlinkVersion,
    /// Whether the frame carried a (verified, if signing is configured) signature.
    pub signed: bool,
    /// The decoded message (ArduPilot dialect, which includes `common`).
    pub message: MavMessage,
}

/// Counters of the decoder. A rejected candidate is counted once under its reason; bytes skipped
/// while resynchronising (including the marker of a rejected candidate) count as garbage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DecodeStats {
    /// Bytes pushed into the decoder.
    pub bytes: u64,
    /// Frames decoded and accepted.
    pub frames: u64,
    /// Bytes skipped while looking for a frame marker (line noise, truncated frames).
    pub garbage_bytes: u64,
    /// Frame candidates of a known message whose CRC did not match (corrupted or false marker).
    pub crc_errors: u64,
    /// Frame candidates with a message id this dialect does not know (cannot be checked).
    pub unknown_messages: u64,
    /// Frames with a valid CRC whose payload did not decode (e.g. an out-of-range enum).
    pub parse_errors: u64,
    /// Signed frames whose signature (or timestamp) was rejected.
    pub signature_errors: u64,
    /// Unsigned frames rejected because signing is required.
    pub unsigned_rejected: u64,
    /// MAVLink 2 frames with incompatibility flags this decoder does not support.
    pub unsupported_flags: u64,
}

impl DecodeStats {
    /// Sum of all error counters (CRC, unknown, parse, signature, unsigned, flags).
    pub fn errors(&self) -> u64 {
        self.crc_errors
            + self.unknown_messages
            + self.parse_errors
            + self.signature_errors
            + self.unsigned_rejected
            + self.unsupported_flags
    }
}

/// Which message ids the dialect knows, as a bitmap over the 16-bit range used by all dialects
/// shipped with `mavlink` (ids ≥ 65536 are treated as unknown).
fn known_ids() -> &'static [u64; 1024] {
    static KNOWN: OnceLock<[u64; 1024]> = OnceLock::new();
    KNOWN.get_or_init(|| {
        let mut bits = [0u64; 1024];
        for id in 0..65_536u32 {
            if MavMessage::default_message_from_id(id).is_some() {
                bits[(id / 64) as usize] |= 1 << (id % 64);
            }
        }
        bits
    })
}

fn is_known(id: u32) -> bool {
    id < 65_536 && known_ids()[(id / 64) as usize] & (1 << (id % 64)) != 0
}

/// Streaming MAVLink decoder. Push bytes as they arrive with [`Decoder::push`], then call
/// [`Decoder::next_frame`] until it returns `None`. Never panics on any input.
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    stats: DecodeStats,
    signing: Option<Arc<Signing>>,
}

impl std::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Decoder")
            .field("buffered", &(self.buf.len() - self.start))
            .field("stats", &self.stats)
            .field("signing", &self.signing.is_some())
            .finish()
    }
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new(None)
    }
}

impl Decoder {
    /// A decoder; with `signing`, signed frames are verified and unsigned ones rejected unless
    /// the signing configuration allows them.
    pub fn new(signing: Option<Arc<Signing>>) -> Self {
        // Build the id table now rather than on the first frame.
        let _ = known_ids();
        Self {
            buf: Vec::with_capacity(16 * 1024),
            start: 0,
            stats: DecodeStats::default(),
            signing,
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 && self.start >= self.buf.len() / 2 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
        self.stats.bytes += bytes.len() as u64;
    }

    /// Bytes buffered but not yet consumed (a partial frame, at most).
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Drops buffered bytes (after a reconnect, a partial frame from the old device is garbage).
    pub fn reset_buffer(&mut self) {
        self.stats.garbage_bytes += self.buffered() as u64;
        self.buf.clear();
        self.start = 0;
    }

    /// The counters so far.
    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// The next complete, valid frame in the buffer, or `None` when more bytes are needed.
    /// Invalid candidates are counted in [`DecodeStats`] and skipped.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let avail = &self.buf[self.start..];
            let Some(pos) = avail.iter().position(|&b| b == STX_V2 || b == STX_V1) else {
                self.stats.garbage_bytes += avail.len() as u64;
                self.start = self.buf.len();
                return None;
            };
            self.stats.garbage_bytes += pos as u64;
            self.start += pos;
            match self.try_frame_at_start() {
                Candidate::NeedMore => return None,
                Candidate::Frame(frame, len) => {
                    self.start += len;
                    self.stats.frames += 1;
                    return Some(frame);
                }
                Candidate::RejectWhole(len) => self.start += len,
                Candidate::RejectMarker => {
                    // Retry from the next byte: the marker may have been noise.
                    self.stats.garbage_bytes += 1;
                    self.start += 1;
                }
            }
        }
    }

    fn try_frame_at_start(&mut self) -> Candidate {
        let b = &self.buf[self.start..];
        if b[0] == STX_V2 {
            if b.len() < V2_HEADER {
                return Candidate::NeedMore;
            }
            let len = usize::from(b[1]);
            let incompat = b[2];
            if incompat & !IFLAG_SIGNED != 0 {
                self.stats.unsupported_flags += 1;
                return Candidate::RejectMarker;
            }
            let signed = incompat & IFLAG_SIGNED != 0;
            let body = V2_HEADER + len;
            let total = body + CRC_LEN + if signed { SIGNATURE_LEN } else { 0 };
            let msgid = u32::from_le_bytes([b[7], b[8], b[9], 0]);
            if !is_known(msgid) {
                self.stats.unknown_messages += 1;
                return Candidate::RejectMarker;
            }
            if b.len() < total {
                return Candidate::NeedMore;
            }
            let crc = u16::from_le_bytes([b[body], b[body + 1]]);
            if calculate_crc(&b[1..body], MavMessage::extra_crc(msgid)) != crc {
                self.stats.crc_errors += 1;
                return Candidate::RejectMarker;
            }
            // CRC valid: from here on a rejection consumes the whole frame.
            if let Some(signing) = &self.signing {
                if signed {
                    let mut raw = MAVLinkV2MessageRaw::new();
                    raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
                    if !signing.verify(&raw) {
                        self.stats.signature_errors += 1;
                        return Candidate::RejectWhole(total);
                    }
                } else if !signing.allows_unsigned() {
                    self.stats.unsigned_rejected += 1;
                    return Candidate::RejectWhole(total);
                }
            }
            if let Ok(message) = MavMessage::parse(MavlinkVersion::V2, msgid, &b[V2_HEADER..body]) {
                Candidate::Frame(
                    Frame {
                        system_id: b[5],
                        component_id: b[6],
                        sequence: b[4],
                        version: MavlinkVersion::V2,
                        signed,
                        message,
                    },
                    total,
                )
            } else {
                self.stats.parse_errors += 1;
                Candidate::RejectWhole(total)
            }
        } else {
            if b.len() < V1_HEADER {
                return Candidate::NeedMore;
            }
            let len = usize::from(b[1]);
            let body = V1_HEADER + len;
            let total = body + CRC_LEN;
            let msgid = u32::from(b[5]);
            if !is_known(msgid) {
                self.stats.unknown_messages += 1;
                return Candidate::RejectMarker;
            }
            if b.len() < total {
                return Candidate::NeedMore;
            }
            let crc = u16::from_le_bytes([b[body], b[body + 1]]);
            if calculate_crc(&b[1..body], MavMessage::extra_crc(msgid)) != crc {
                self.stats.crc_errors += 1;
                return Candidate::RejectMarker;
            }
            if let Some(signing) = &self.signing
                && !signing.allows_unsigned()
            {
                self.stats.unsigned_rejected += 1;
                return Candidate::RejectWhole(total);
            }
            if let Ok(message) = MavMessage::parse(MavlinkVersion::V1, msgid, &b[V1_HEADER..body]) {
                Candidate::Frame(
                    Frame {
                        system_id: b[3],
                        component_id: b[4],
                        sequence: b[2],
                        version: MavlinkVersion::V1,
                        signed: false,
                        message,
                    },
                    total,
                )
            } else {
                self.stats.parse_errors += 1;
                Candidate::RejectWhole(total)
            }
        }
    }
}

// Reason: a transient return value, never stored; boxing the frame would allocate per frame.
#[allow(clippy::large_enum_variant)]
enum Candidate {
    NeedMore,
    Frame(Frame, usize),
    RejectWhole(usize),
    RejectMarker,
}

/// Encodes messages into MAVLink 2 frames from one (system, component) with a running sequence
/// number, signing them when a signing configuration is given.
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
    signing: Option<Arc<Signing>>,
    raw: MAVLinkV2MessageRaw,
}

impl std::fmt::Debug for Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Encoder")
            .field("system_id", &self.system_id)
            .field("component_id", &self.component_id)
            .field("sequence", &self.sequence)
            .field("signing", &self.signing.is_some())
            .finish_non_exhaustive()
    }
}

impl Encoder {
    /// An encoder sending as `system_id`/`component_id`.
    pub fn new(system_id: u8, component_id: u8, signing: Option<Arc<Signing>>) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
            signing,
            raw: MAVLinkV2MessageRaw::new(),
        }
    }

    /// Encodes `message` as the next frame and returns its bytes (valid until the next call).
    pub fn encode(&mut self, message: &MavMessage) -> &[u8] {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        match &self.signing {
            Some(signing) if signing.signs_outgoing() => {
                self.raw.serialize_message_for_signing(header, message);
                signing.sign(&mut self.raw);
            }
            _ => {
                // `serialize_message` keeps the flags already in the buffer; clear them.
                *self.raw.incompatibility_flags_mut() = 0;
                self.raw.serialize_message(header, message);
            }
        }
        self.raw.raw_bytes()
    }

    /// The sequence number the next frame will carry.
    pub fn next_sequence(&self) -> u8 {
        self.sequence
    }
}

/// Length of a MAVLink 2 frame carrying message `D` with its full (untruncated) payload, plus
/// the signature trailer when `signed` [bytes]. Trailing-zero truncation can only make real frames
/// shorter, so this is the worst case a link budget must carry.
pub fn max_frame_len<D: MessageData>(signed: bool) -> usize {
    V2_OVERHEAD + D::ENCODED_LEN + if signed { SIGNATURE_LEN } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dialect::{ATTITUDE_DATA, HEARTBEAT_DATA};
    use crate::signing::SigningKey;
    use quadd_dynamics::sensors::Rng;

    fn attitude(i: u32) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: i,
            roll: i as f32 * 1e-3,
            ..Default::default()
        })
    }

    fn index_of(f: &Frame) -> u32 {
        match &f.message {
            MavMessage::ATTITUDE(a) => a.time_boot_ms,
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn round_trip_in_arbitrary_chunks() {
        let mut enc = Encoder::new(1, 1, None);
        let mut bytes = Vec::new();
        for i in 0..50 {
            bytes.extend_from_slice(enc.encode(&attitude(i)));
        }
        bytes.extend_from_slice(enc.encode(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())));
        let mut dec = Decoder::default();
        let mut got = Vec::new();
        for chunk in bytes.chunks(7) {
            dec.push(chunk);
            while let Some(f) = dec.next_frame() {
                got.push(f);
            }
        }
        assert_eq!(got.len(), 51);
        for (i, f) in got.iter().take(50).enumerate() {
            assert_eq!(
                (index_of(f), f.sequence, f.system_id),
                (i as u32, i as u8, 1)
            );
        }
        assert_eq!(dec.stats().errors(), 0);
        assert_eq!(dec.stats().garbage_bytes, 0);
        assert_eq!(dec.stats().bytes, bytes.len() as u64);
    }

    #[test]
    fn garbage_truncation_and_bit_flips_lose_no_intact_frame() {
        let mut rng = Rng::new(99);
        let mut enc = Encoder::new(1, 1, None);
        let mut stream = Vec::new();
        let mut intact = Vec::new();
        let mut corrupted = 0u64;
        for i in 0..2000u32 {
            // Random garbage, biased towards frame markers.
            for _ in 0..(rng.next_u64() % 12) {
                let r = rng.next_u64();
                stream.push(if r.is_multiple_of(5) { STX_V2 } else { r as u8 });
            }
            let frame = enc.encode(&attitude(i)).to_vec();
            let roll = rng.uniform();
            if roll < 0.1 {
                // Flip one bit anywhere after the marker.
                let mut f = frame.clone();
                let bit = 8 + (rng.next_u64() as usize % ((f.len() - 1) * 8));
                f[bit / 8] ^= 1 << (bit % 8);
                stream.extend_from_slice(&f);
                corrupted += 1;
            } else if roll < 0.15 {
                let cut = 1 + rng.next_u64() as usize % (frame.len() - 1);
                stream.extend_from_slice(&frame[..cut]);
                corrupted += 1;
            } else {
                stream.extend_from_slice(&frame);
                intact.push(i);
            }
        }
        let mut dec = Decoder::default();
        let mut got = Vec::new();
        for chunk in stream.chunks(61) {
            dec.push(chunk);
            while let Some(f) = dec.next_frame() {
                got.push(index_of(&f));
            }
        }
        assert_eq!(got, intact);
        let s = dec.stats();
        assert!(
            s.errors() >= corrupted,
            "{s:?} vs {corrupted} corrupted frames"
        );
        assert!(s.garbage_bytes > 0);
    }

    #[test]
    fn signed_frames_verify_and_bad_signatures_are_rejected() {
        let key = SigningKey::from_bytes([3u8; 32]);
        let other = SigningKey::from_bytes([4u8; 32]);
        let good = Arc::new(Signing::new(&key, 0, false));
        let mut enc = Encoder::new(1, 1, Some(Arc::new(Signing::new(&key, 0, false))));
        let mut bad_enc = Encoder::new(1, 1, Some(Arc::new(Signing::new(&other, 0, false))));
        let mut plain = Encoder::new(1, 1, None);
        let mut dec = Decoder::new(Some(good));
        dec.push(enc.encode(&attitude(1)));
        dec.push(bad_enc.encode(&attitude(2)));
        dec.push(plain.encode(&attitude(3)));
        dec.push(enc.encode(&attitude(4)));
        let got: Vec<_> = std::iter::from_fn(|| dec.next_frame()).collect();
        assert_eq!(got.iter().map(index_of).collect::<Vec<_>>(), [1, 4]);
        assert!(got.iter().all(|f| f.signed));
        assert_eq!(dec.stats().signature_errors, 1);
        assert_eq!(dec.stats().unsigned_rejected, 1);
    }
}
