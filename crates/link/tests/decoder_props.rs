//! Property tests (issue 13): the MAVLink decoder takes arbitrary bytes, in arbitrary pieces,
//! without panicking, without growing its buffer beyond one frame, and without losing a valid
//! frame that follows the garbage.

#![allow(clippy::unwrap_used, reason = "tests")]

use proptest::prelude::*;
use quadd_link::dialect::{self, MavMessage};
use quadd_link::{Decoder, Encoder};

/// The largest MAVLink 2 frame: 10 header + 255 payload + 2 CRC + 13 signature bytes.
const MAX_FRAME: usize = 280;

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: 7,
        mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
        autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: dialect::MavModeFlag::empty(),
        system_status: dialect::MavState::MAV_STATE_STANDBY,
        mavlink_version: 3,
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_the_buffer_stays_bounded(
        pieces in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..600), 0..40),
    ) {
        let mut d = Decoder::new(None);
        let mut pushed = 0u64;
        for p in &pieces {
            d.push(p);
            pushed += p.len() as u64;
            while d.next_frame().is_some() {}
            // After draining, what is kept is at most a partial frame.
            prop_assert!(d.buffered() < MAX_FRAME, "{} bytes buffered", d.buffered());
        }
        prop_assert_eq!(d.stats().bytes, pushed);
    }

    #[test]
    fn a_valid_frame_after_garbage_is_decoded(
        garbage in prop::collection::vec(any::<u8>(), 0..2000),
        split in 0usize..64,
    ) {
        let mut e = Encoder::new(1, 1, None);
        let frame = e.encode(&heartbeat()).to_vec();
        let mut d = Decoder::new(None);
        d.push(&garbage);
        while d.next_frame().is_some() {}
        // Garbage may end in a false start marker whose length byte claims up to a whole
        // frame: enough copies to pass MAX_FRAME bytes guarantee one is found whole.
        let copies = MAX_FRAME / frame.len() + 2;
        let tail: Vec<u8> = frame.iter().copied().cycle().take(frame.len() * copies).collect();
        let cut = split.min(tail.len());
        d.push(&tail[..cut]);
        let mut got = Vec::new();
        while let Some(f) = d.next_frame() { got.push(f); }
        d.push(&tail[cut..]);
        while let Some(f) = d.next_frame() { got.push(f); }
        prop_assert!(
            got.iter().any(|f| matches!(f.message, MavMessage::HEARTBEAT(ref h) if h.custom_mode == 7)),
            "no heartbeat among {} frames", got.len()
        );
    }
}
