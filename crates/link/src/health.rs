//! Link health: a pure state machine over injected time that turns device events, received
//! frames and heartbeats into a [`LinkState`], and a TIMESYNC clock-offset estimator.

use serde::{Deserialize, Serialize};

/// What the daemon's failsafes look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkState {
    /// Nothing heard from the vehicle yet since the link was started.
    Connecting,
    /// Telemetry and heartbeats are fresh.
    Up,
    /// Telemetry is late (older than `degraded_after_s`) or the vehicle's heartbeat is missing
    /// (older than `heartbeat_timeout_s`), but telemetry is younger than `lost_after_s`.
    Degraded,
    /// No telemetry for `lost_after_s`, or the device is gone, after having been up.
    Lost,
}

/// Thresholds of the health state machine.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HealthConfig {
    /// Telemetry age after which the link is `Degraded` [s]. Default 0.2 s.
    pub degraded_after_s: f64,
    /// Telemetry age after which the link is `Lost` [s]. Default 0.5 s.
    pub lost_after_s: f64,
    /// Vehicle heartbeat age after which the link is `Degraded` [s]. Default 3.5 s (three
    /// missed 1 Hz heartbeats).
    pub heartbeat_timeout_s: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            degraded_after_s: 0.2,
            lost_after_s: 0.5,
            heartbeat_timeout_s: 3.5,
        }
    }
}

/// The state machine. Feed it events with their time [s, monotonic]; ask `state(now)`.
#[derive(Debug, Clone)]
pub struct HealthMonitor {
    config: HealthConfig,
    device_open: bool,
    ever_up: bool,
    opened_s: Option<f64>,
    last_rx_s: Option<f64>,
    last_heartbeat_s: Option<f64>,
}

impl HealthMonitor {
    /// A monitor with `config`, device closed, nothing heard.
    pub fn new(config: HealthConfig) -> Self {
        Self {
            config,
            device_open: false,
            ever_up: false,
            opened_s: None,
            last_rx_s: None,
            last_heartbeat_s: None,
        }
    }

    /// The device was opened at `now_s`. Frames from before it no longer count.
    pub fn on_device_open(&mut self, now_s: f64) {
        self.device_open = true;
        self.opened_s = Some(now_s);
        self.last_rx_s = None;
        self.last_heartbeat_s = None;
    }

    /// The device vanished or failed at `now_s`.
    pub fn on_device_lost(&mut self, _now_s: f64) {
        self.device_open = false;
        self.last_rx_s = None;
        self.last_heartbeat_s = None;
    }

    /// An accepted frame from the vehicle arrived at `now_s`.
    pub fn on_frame(&mut self, now_s: f64) {
        self.last_rx_s = Some(now_s);
        self.ever_up = true;
    }

    /// The vehicle's heartbeat arrived at `now_s` (also call `on_frame`).
    pub fn on_heartbeat(&mut self, now_s: f64) {
        self.last_heartbeat_s = Some(now_s);
    }

    /// Whether the device is open.
    pub fn device_open(&self) -> bool {
        self.device_open
    }

    /// Age of the last accepted frame [s].
    pub fn telemetry_age_s(&self, now_s: f64) -> Option<f64> {
        self.last_rx_s.map(|t| now_s - t)
    }

    /// Age of the last vehicle heartbeat [s].
    pub fn heartbeat_age_s(&self, now_s: f64) -> Option<f64> {
        self.last_heartbeat_s.map(|t| now_s - t)
    }

    /// The state at `now_s`.
    pub fn state(&self, now_s: f64) -> LinkState {
        let down = if self.ever_up {
            LinkState::Lost
        } else {
            LinkState::Connecting
        };
        if !self.device_open {
            return down;
        }
        let Some(rx_age) = self.telemetry_age_s(now_s) else {
            return down;
        };
        if rx_age > self.config.lost_after_s {
            return LinkState::Lost;
        }
        // Heartbeat age counts from the device open when none has arrived yet.
        let hb_age = self
            .heartbeat_age_s(now_s)
            .or_else(|| self.opened_s.map(|t| now_s - t))
            .unwrap_or(0.0);
        if rx_age > self.config.degraded_after_s || hb_age > self.config.heartbeat_timeout_s {
            LinkState::Degraded
        } else {
            LinkState::Up
        }
    }
}

/// TIMESYNC estimator (<https://mavlink.io/en/services/timesync.html>). The host sends
/// `TIMESYNC{tc1 = 0, ts1 = host_ns}`; the vehicle answers `{tc1 = vehicle_ns, ts1 = host_ns}`.
/// For each answer, RTT = now − ts1 and offset = tc1 − (ts1 + now)/2 (vehicle minus host).
/// The estimate is the offset of the lowest-RTT answer among the last `window` answers (least
/// queueing error); answers with RTT above `max_rtt_s` are discarded.
#[derive(Debug, Clone)]
pub struct TimeSync {
    window: Vec<(f64, f64)>,
    capacity: usize,
    next: usize,
    max_rtt_s: f64,
    last_rtt_s: Option<f64>,
}

impl TimeSync {
    /// An estimator over the last `capacity` (≥ 1) answers, discarding RTTs above `max_rtt_s`.
    pub fn new(capacity: usize, max_rtt_s: f64) -> Self {
        Self {
            window: Vec::with_capacity(capacity.max(1)),
            capacity: capacity.max(1),
            next: 0,
            max_rtt_s,
            last_rtt_s: None,
        }
    }

    /// Handles an answer received at host time `now_ns` [ns]: `tc1_ns` vehicle time, `ts1_ns`
    /// the echoed host request time. Returns the sample's RTT [s] if accepted.
    pub fn on_response(&mut self, tc1_ns: i64, ts1_ns: i64, now_ns: i64) -> Option<f64> {
        let rtt_s = (now_ns - ts1_ns) as f64 * 1e-9;
        if !(0.0..=self.max_rtt_s).contains(&rtt_s) || tc1_ns <= 0 {
            return None;
        }
        let offset_s = (tc1_ns as f64 - (ts1_ns as f64 + now_ns as f64) * 0.5) * 1e-9;
        if self.window.len() < self.capacity {
            self.window.push((rtt_s, offset_s));
        } else {
            self.window[self.next] = (rtt_s, offset_s);
            self.next = (self.next + 1) % self.capacity;
        }
        self.last_rtt_s = Some(rtt_s);
        Some(rtt_s)
    }

    /// Vehicle-minus-host clock offset [s]: vehicle_time ≈ host_time + offset.
    pub fn offset_s(&self) -> Option<f64> {
        self.window
            .iter()
            .copied()
            .reduce(|a, b| if b.0 < a.0 { b } else { a })
            .map(|(_, o)| o)
    }

    /// RTT of the most recent accepted answer [s].
    pub fn last_rtt_s(&self) -> Option<f64> {
        self.last_rtt_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_fresh_telemetry_then_up_degraded_lost_by_age() {
        let mut h = HealthMonitor::new(HealthConfig::default());
        assert_eq!(h.state(0.0), LinkState::Connecting);
        h.on_device_open(1.0);
        assert_eq!(h.state(1.1), LinkState::Connecting);
        h.on_frame(1.2);
        h.on_heartbeat(1.2);
        assert_eq!(h.state(1.3), LinkState::Up);
        assert_eq!(h.state(1.45), LinkState::Degraded);
        assert_eq!(h.state(1.71), LinkState::Lost);
        h.on_frame(2.0);
        assert_eq!(h.state(2.0), LinkState::Up);
        // Telemetry fresh but the heartbeat is 3.6 s old.
        h.on_frame(4.8);
        assert_eq!(h.state(4.8), LinkState::Degraded);
    }

    #[test]
    fn device_loss_is_lost_immediately_and_reopen_needs_traffic() {
        let mut h = HealthMonitor::new(HealthConfig::default());
        h.on_device_open(0.0);
        h.on_frame(0.1);
        h.on_heartbeat(0.1);
        assert_eq!(h.state(0.1), LinkState::Up);
        h.on_device_lost(0.15);
        assert_eq!(h.state(0.15), LinkState::Lost);
        h.on_device_open(1.0);
        assert_eq!(h.state(1.0), LinkState::Lost);
        h.on_frame(1.1);
        assert_eq!(h.state(1.1), LinkState::Up);
    }

    #[test]
    fn timesync_picks_lowest_rtt_offset() {
        let mut ts = TimeSync::new(4, 1.0);
        // Vehicle clock = host + 5 s. Symmetric 2 ms RTT.
        let off = 5_000_000_000i64;
        assert_eq!(
            ts.on_response(1_001_000_000 + off, 1_000_000_000, 1_002_000_000),
            Some(0.002)
        );
        // Asymmetric, slow answer: 50 ms, reply delayed on the way back.
        ts.on_response(2_001_000_000 + off, 2_000_000_000, 2_050_000_000);
        assert!((ts.offset_s().unwrap() - 5.0).abs() < 1e-9);
        assert_eq!(ts.last_rtt_s(), Some(0.05));
        // Too slow: discarded.
        assert_eq!(
            ts.on_response(3_000_000_000, 1_000_000_000, 3_000_000_000),
            None
        );
    }
}
