//! Benchmarks of the daemon's hot paths:
//!
//! * `tick_io` — executor overhead per tick without physics: every topic of one tick published
//!   on iceoryx2, received by one subscriber per topic, and queued for the recorder.
//! * `ipc_hop` — one iceoryx2 hop (publish → receive in another thread); the p50 / p99 of the
//!   one-way latency are printed (criterion reports medians only).
//! * `camera_frame` — a 640×480 gray frame across `camera/image`: written once into the loaned
//!   shared-memory sample, received and read in place by a subscriber (no copy in the hop).
//! * `state_feedback_tick` — supervisor + law + allocation of the paper profile (stages 4–5,
//!   `quadd_flight::paper::StateFeedback::tick`).
//! * `sim_example3` — a whole `--sim --scenario example3` run (20 s simulated) with publishing
//!   and recording; its × real time is printed.

#![allow(
    clippy::unwrap_used,
    reason = "benchmark set-up: a panic is the failure report"
)]

use std::collections::BTreeMap;
use std::hint::black_box;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::prelude::*;
use quadd_config::Config;
use quadd_config::scenario::{ScenarioName, paper_run, paper_scenario};
use quadd_daemon::clock::{SimClock, monotonic_ns};
use quadd_daemon::executor::run_paper;
use quadd_daemon::ipc::{self as qipc, Publishers};
use quadd_flight::paper::{StateFeedback, StateInput};
use quadd_log::recorder::{Recorder, RecorderConfig};
use quadd_log::topics::{
    self, CommandSample, ImuPayload, MarkerSample, StateSample, TickRecord, TimingSample,
};

fn record(t: f64) -> TickRecord {
    let s = StateSample {
        t,
        state: [0.1; 12],
    };
    TickRecord {
        truth: Some(s),
        estimate: s,
        command: CommandSample {
            t,
            u: 7.8,
            moments: [0.0; 3],
            omega: [2600.0; 4],
            mode: 1,
            saturated: 0,
        },
        marker: Some(MarkerSample {
            t,
            position_ned_m: [0.0; 3],
            reproj_err_px: 0.0,
            id: 0,
            visible: 0,
        }),
        imu: Some(ImuPayload {
            t,
            gyro: [0.0; 3],
            accel: [0.0, 0.0, -9.81],
            mag: [0.35, 0.0, 0.35],
        }),
        timing: TimingSample {
            t,
            period_us: 5000.0,
            compute_us: 5.0,
            tick: 0,
            deadline_miss: 0,
            reserved: 0,
        },
    }
}

fn instance(tag: &str) -> String {
    format!("bench_{tag}_{}", std::process::id())
}

fn subscriber<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Service>,
    inst: &str,
    topic: topics::Topic,
) -> iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()> {
    let name: ServiceName = topic.service_name(inst).as_str().try_into().unwrap();
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .open()
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap()
}

fn tick_io(c: &mut Criterion) {
    qipc::quiet_logs();
    let inst = instance("tick");
    let mut publishers = Publishers::new(qipc::create_node(&inst).unwrap(), &inst).unwrap();
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let s_truth = subscriber::<StateSample>(&node, &inst, topics::TRUTH_STATE);
    let s_est = subscriber::<StateSample>(&node, &inst, topics::ESTIMATE_STATE);
    let s_cmd = subscriber::<CommandSample>(&node, &inst, topics::CONTROL_COMMAND);
    let s_marker = subscriber::<MarkerSample>(&node, &inst, topics::VISION_MARKER);
    let s_imu = subscriber::<ImuPayload>(&node, &inst, topics::IMU);
    let s_timing = subscriber::<TimingSample>(&node, &inst, topics::LOOP_TIMING);
    let s_pose = subscriber::<topics::PoseSample>(&node, &inst, topics::POSE);
    let dir = std::env::temp_dir().join(format!("quadd-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let recorder = Recorder::start(&RecorderConfig {
        path: dir.join("tick.mcap"),
        chunk_size_bytes: 64 * 1024,
        zstd_level: 3,
        queue_capacity: 2048,
        drop_when_full: true,
        metadata: BTreeMap::new(),
    })
    .unwrap();
    let r = record(1.0);
    c.bench_function(
        "tick_io (7 publishes + 7 receives + recorder enqueue)",
        |b| {
            b.iter(|| {
                publishers.publish(black_box(&r));
                recorder.tick(&r);
                let mut n = 0;
                n += usize::from(s_truth.receive().unwrap().is_some());
                n += usize::from(s_est.receive().unwrap().is_some());
                n += usize::from(s_cmd.receive().unwrap().is_some());
                n += usize::from(s_marker.receive().unwrap().is_some());
                n += usize::from(s_imu.receive().unwrap().is_some());
                n += usize::from(s_timing.receive().unwrap().is_some());
                n += usize::from(s_pose.receive().unwrap().is_some());
                black_box(n)
            });
        },
    );
    let stats = recorder.finish().unwrap();
    eprintln!(
        "tick_io: recorder wrote {} messages, dropped {} ticks (real-time queue policy)",
        stats.messages, stats.dropped
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn ipc_hop(c: &mut Criterion) {
    qipc::quiet_logs();
    let inst = instance("hop");
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name: ServiceName = format!("quadd/{inst}/hop").as_str().try_into().unwrap();
    let service = node
        .service_builder(&name)
        .publish_subscribe::<StateSample>()
        .subscriber_max_buffer_size(256)
        .open_or_create()
        .unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let latencies = {
        let done = Arc::clone(&done);
        let received = Arc::clone(&received);
        std::thread::spawn(move || {
            let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
            let sub = node
                .service_builder(&name)
                .publish_subscribe::<StateSample>()
                .open()
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            let mut lat = Vec::with_capacity(1 << 20);
            while !done.load(Ordering::Relaxed) {
                while let Some(s) = sub.receive().unwrap() {
                    let now = monotonic_ns();
                    if lat.len() < lat.capacity() {
                        lat.push(now.saturating_sub(s.t.to_bits()));
                    }
                    received.fetch_add(1, Ordering::Release);
                }
                std::hint::spin_loop();
            }
            lat
        })
    };
    // Give the subscriber time to connect.
    std::thread::sleep(Duration::from_millis(200));
    // Ping-pong: one sample in flight, so the latency is the hop itself, not queueing.
    let mut sent = 0u64;
    c.bench_function("ipc_hop publish -> receive (StateSample, 104 B)", |b| {
        b.iter(|| {
            let s = StateSample {
                t: f64::from_bits(monotonic_ns()),
                state: [0.0; 12],
            };
            publisher.send_copy(black_box(s)).unwrap();
            sent += 1;
            let t0 = monotonic_ns();
            while received.load(Ordering::Acquire) < sent && monotonic_ns() - t0 < 50_000_000 {
                std::hint::spin_loop();
            }
        });
    });
    done.store(true, Ordering::Relaxed);
    let mut lat = latencies.join().unwrap();
    lat.sort_unstable();
    if !lat.is_empty() {
        let q = |p: f64| lat[((lat.len() as f64 * p) as usize).min(lat.len() - 1)] as f64 * 1e-3;
        eprintln!(
            "ipc_hop one-way latency over {} samples: p50 {:.2} us, p99 {:.2} us, max {:.2} us",
            lat.len(),
            q(0.5),
            q(0.99),
            lat[lat.len() - 1] as f64 * 1e-3
        );
    }
}

fn camera_frame(c: &mut Criterion) {
    qipc::quiet_logs();
    let inst = instance("cam");
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let mut camera = qipc::CameraPublisher::new(&node, &inst).unwrap();
    let sub = subscriber::<topics::CameraFrame>(&node, &inst, topics::CAMERA_IMAGE);
    let pixels = vec![7u8; topics::FRAME_WIDTH * topics::FRAME_HEIGHT];
    c.bench_function(
        "camera_frame 640x480 publish (one write) + receive in place",
        |b| {
            b.iter(|| {
                assert!(camera.publish(1.0, black_box(&pixels)));
                let f = sub.receive().unwrap().unwrap();
                let p = &f.payload().pixels;
                black_box(u32::from(p[0]) + u32::from(p[p.len() - 1]))
            });
        },
    );
}

fn control(c: &mut Criterion) {
    let config = Config::default();
    let scenario = paper_scenario(ScenarioName::Example3, &config).unwrap();
    let mut onboard =
        StateFeedback::new(&scenario.controller, &config.vehicle, scenario.setpoint).unwrap();
    let x = StateInput {
        t: 1.0,
        state: quadd_dynamics::State::from([
            0.01, -0.02, 0.03, 0.0, 0.1, 0.0, 0.05, -0.04, 0.01, 0.1, 0.0, -0.1,
        ]),
        imu: None,
    };
    c.bench_function("state_feedback_tick (supervisor + law + allocation)", |b| {
        b.iter(|| onboard.tick(black_box(&x)).unwrap());
    });
}

fn sim_example3(c: &mut Criterion) {
    qipc::quiet_logs();
    let config = Config::default();
    let scenario = paper_scenario(ScenarioName::Example3, &config).unwrap();
    let run = paper_run(scenario, &config, None);
    let inst = instance("sim");
    let dir = std::env::temp_dir().join(format!("quadd-bench-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    let mut factors = Vec::new();
    group.bench_function("example3 20 s (publish + record)", |b| {
        b.iter(|| {
            let mut publishers = Publishers::new(qipc::create_node(&inst).unwrap(), &inst).unwrap();
            let recorder = Recorder::start(&RecorderConfig {
                path: dir.join("ex3.mcap"),
                chunk_size_bytes: 64 * 1024,
                zstd_level: 3,
                queue_capacity: 2048,
                drop_when_full: false,
                metadata: BTreeMap::new(),
            })
            .unwrap();
            let out = run_paper(
                &run,
                &config,
                &mut SimClock::new(5_000_000),
                Some(&mut publishers),
                Some(&recorder),
            )
            .unwrap();
            recorder.finish().unwrap();
            factors.push(out.final_t / out.wall_s);
            black_box(out.final_state)
        });
    });
    group.finish();
    factors.sort_by(f64::total_cmp);
    if !factors.is_empty() {
        eprintln!(
            "sim example3: median {:.0}x real time over {} runs",
            factors[factors.len() / 2],
            factors.len()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(
    benches,
    tick_io,
    ipc_hop,
    camera_frame,
    control,
    sim_example3
);
criterion_main!(benches);
